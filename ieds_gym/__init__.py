"""ieds-gym: harmonic torque-ripple suppression benchmark."""
__version__ = "0.1.0"
