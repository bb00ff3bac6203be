"""The binary codec (streams/SCHEMA.md): frames, step and verdict bodies, messages, wire primitives, validation."""
