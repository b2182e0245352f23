"""truebox.generator."""
