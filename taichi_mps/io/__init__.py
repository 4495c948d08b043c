"""Files: atomic writes, summaries, run directories and VTK output. Imports nothing of the physics."""
