from taichi_mps.apps.cli import console

console()
