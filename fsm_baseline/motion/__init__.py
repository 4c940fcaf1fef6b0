"""Lane-driving motion: speed profiles and paths turned into trajectories."""
