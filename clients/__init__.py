"""Clients of the services: they speak only the wire protocol (docs/protocol.md). The Python
session client, the session runner that drives any user (protocols/teleop.py) through a
session, simulated users over Zenoh, and the keyboard client."""
