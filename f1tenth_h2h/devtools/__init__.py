"""Tools for working on the package itself (not needed to use it): the import-layer graph."""
