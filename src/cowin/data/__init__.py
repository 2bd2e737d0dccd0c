"""Dataset loaders and writers; every loader returns `cowin.data.frame.Frame`."""
