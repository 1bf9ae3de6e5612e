"""brdflab's engine: pure numpy/scipy, no Qt, no device I/O."""
