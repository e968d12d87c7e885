"""Services and the `assist` command line."""
