"""The wire contract (key space, schemas, encodings). It arrives with the Zenoh services
(issue 3); the in-process study of issue 2 does not use the wire yet."""
