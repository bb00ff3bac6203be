"""marlguard.streams: the contract between the generator and the detector.

Where to find what:

- ``records``      the record types (Begin, Step, Truth, End, Verdict, Diagnostic)
- ``codec``        encode/decode of one record (byte layout in SCHEMA.md); ``codec_step`` its hot path
- ``validate``     the rules a record must satisfy, shared by both directions
- ``envspec``      agents, roles, observation sizes and landmarks of each environment
- ``keys``         Zenoh key layout, shards, liveliness and diagnostics keys
- ``session``      Zenoh session configuration from one place (mode, endpoints, TLS, auth, ACL)
- ``publish`` / ``subscribe`` / ``alive``   long-lived publishers, decoding subscribers, liveliness
- ``dataset`` / ``dataset_schema`` / ``tap``   Parquet datasets and recording a live stream into one
- ``metrics`` / ``seeds``   the shared definitions: returns, drops, environment metrics, seed ranges
- ``errors``       CodecError, DatasetError, ConfigError: one-line messages for commands to print
"""
