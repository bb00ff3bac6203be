"""Zenoh transport: key layout, sessions, publishers, subscribers, liveliness, access control."""
