"""STC skeleton core: pure numpy/scipy functions on arrays, no I/O."""
