"""Perception on the real robots: people (and the robot's base) from a motion-capture system, published
as ``HumanDetections`` (and ``MocapBasePose``) — what the simulated world publishes in simulation.

Sources: OptiTrack NatNet (:mod:`~services.mocap.natnet_wire`, :mod:`~services.mocap.natnet_frame`:
the protocol, pure; :mod:`~services.mocap.natnet_source`: sockets), Vicon DataStream
(:mod:`~services.mocap.vicon_source`) and ROS 2 PoseArray over Zenoh (:mod:`~services.mocap.ros2_source`).
Frames and selection: :mod:`~services.mocap.frames` (pure); config: :mod:`~services.mocap.config`;
the service: :mod:`~services.mocap.service`.
"""
