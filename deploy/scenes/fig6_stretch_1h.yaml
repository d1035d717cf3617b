# Paper Fig. 6, pick and place with the Stretch 3, one person (see fig6_base.yaml).
extends: fig6_base.yaml
robot:
  name: stretch3
  start: [-3.0, 0.0, 0.0]
world:
  walkers:
    # the Stretch 3 drives at 0.2 m/s: the people set off later, to meet it on its way
    h1: {release_delay_s: 8.0}
    h2: {release_delay_s: 6.0}
mission: {file: pick_place_stretch3}   # deploy/missions/pick_place_stretch3.yaml (sequencer)
