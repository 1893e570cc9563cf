"""MuJoCo simulation: procedural worlds, the car, stereo rendering and weather effects."""
