"""HEETR env server: simulated manipulation suites driven over a framed binary protocol.

The Rust side (crate `heetr-env`) starts `python -m heetr_env.server` and talks to it over
stdin/stdout; see docs/ENV_PROTOCOL.md for the wire format.
"""

__version__ = "0.1.0"
PROTOCOL_VERSION = 1
