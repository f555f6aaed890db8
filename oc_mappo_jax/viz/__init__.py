"""Figures of runs and plans: learning curves, UAV tracks, and episode renders (GIF / PNG)."""
