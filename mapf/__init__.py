"""mapf."""
