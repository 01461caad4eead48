"""A third-party agent package, as an opponent author would write one."""
