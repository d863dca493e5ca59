"""DDC runtime: Zenoh-distributed sim / control / eval for single-leg balance on the Unitree G1."""

__version__ = "0.1.0"
