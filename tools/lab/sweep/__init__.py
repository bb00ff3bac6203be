"""Sweeps: every attack x setting x rate against the clean team."""
