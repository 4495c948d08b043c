"""Pictures of particle states (frames, 3D views). Imports core.kinds only."""
