"""marlguard.streams: the contract between the generator and the detector (ARCHITECTURE.md, "Packages").

Where to find what:

- ``records``      the record types (Begin, Step, Truth, End, Verdict, Diagnostic)
- ``codec/``       the binary codec (byte layout in SCHEMA.md): ``frame`` one record, ``step`` the step body's
                   hot path, ``block`` many step frames at once, ``verdicts`` a micro-batch of verdicts,
                   ``message`` frames back to back, ``wire`` bounds-checked primitives, ``validate`` the rules
                   a record must satisfy in both directions
- ``transport/``   Zenoh: ``keys`` (layout, shards), ``session`` (configuration from one place), ``publish`` /
                   ``subscribe`` / ``alive`` (publishers, decoding subscribers, liveliness), ``acl``
- ``datasets/``    Parquet: ``schema`` (the layout), ``dataset`` (writer and reader), ``tap`` (a live stream
                   into a dataset)
- ``envspec``      agents, roles, observation sizes and landmarks of each environment
- ``metrics`` / ``seeds``   the shared definitions: returns, drops, environment metrics, seed ranges
- ``errors``       the one error hierarchy of marlguard (MarlguardError and its exit codes)
"""
