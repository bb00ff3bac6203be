<<<<<<< HEAD
"""Examples of third-party members: a toy attack and a toy detector, not registered by default."""
=======
"""Examples of extending marlguard from outside: a detector model written against the protocol."""
>>>>>>> wt-detector
