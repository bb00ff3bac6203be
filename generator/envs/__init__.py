"""Environments: the mpe2 adapter, the numpy twin proven equal to it, and batched backends over both."""
