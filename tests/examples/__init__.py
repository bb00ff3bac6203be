"""Examples of extending marlguard from outside: a detector model written against the protocol."""
