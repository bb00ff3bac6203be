"""The live detector service: per-episode state, the watchdog, running statistics."""
