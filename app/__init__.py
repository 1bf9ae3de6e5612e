"""The brdflab GUI and command line."""
