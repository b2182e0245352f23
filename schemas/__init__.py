"""truebox.schemas."""
