"""In-flight reconfiguration (pure): the allocator and controller of a changed formation,
built off the control path and swapped in between two control cycles."""
