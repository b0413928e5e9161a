"""Classical harmonic current controllers (QPMR, FFHC) as policies over the env observation."""
