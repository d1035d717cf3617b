"""The SM2ITH Zenoh router: a Python Zenoh session in router mode (no zenohd binary needed).

It listens on the configured endpoints (default ``tcp/127.0.0.1:7447``; on the robot use
``--zenoh-config deploy/zenoh/robot.json5`` to listen on ``0.0.0.0:7447``), routes between the
clients and peers that connect to it, and logs every session that connects or leaves. Like every
service it also has a liveliness token and a heartbeat.

An open router (no user/password, no client certificates) listening beyond loopback logs a WARNING
at start-up naming those endpoints (:mod:`services.router.exposure`); the secured configuration is
``deploy/zenoh/secure/router.json5`` (see ``deploy/SECURITY.md``).
"""
