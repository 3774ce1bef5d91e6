"""The C runtime: building and caching it, its ctypes bindings (differential, Kalman), and its Python reference (the streaming INS)."""
