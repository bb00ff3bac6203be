"""Model sets: what a detector runs together, where the shipped ones live, and fitting them."""
