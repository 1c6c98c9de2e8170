"""Chaos and spectra: Lyapunov exponents, classification, waterfalls, run-ups."""
