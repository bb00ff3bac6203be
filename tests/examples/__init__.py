"""Examples of third-party members: a toy attack and a toy detector, not registered by default."""
