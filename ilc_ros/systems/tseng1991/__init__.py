"""Tseng-Chen laser-grid vision system."""
