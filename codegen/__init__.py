"""CasADi -> C: emit the toolkit's Functions as C99, build them, and load them back (ctypes)."""
