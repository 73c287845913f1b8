"""Bridges between the renderer's techniques and the misseries core, one module per technique."""
