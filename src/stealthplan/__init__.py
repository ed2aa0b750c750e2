"""stealthplan: stealthy, flyable MAVLink missions over terrain with known radar sites."""

__version__ = "0.1.0"
