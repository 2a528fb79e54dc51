"""dfnet."""
