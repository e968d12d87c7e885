"""The wire contract: key expressions, message schemas and their JSON encoding, version v1.

Importable without a Zenoh session (and without PyBullet or SQLite), so clients, tests and
docs can build and check messages anywhere. docs/protocol.md describes every key and field.
"""

VERSION = "v1"
