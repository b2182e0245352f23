"""truebox.loaders."""
