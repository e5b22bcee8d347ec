"""mapfly."""
