"""The physics (spec §1-§12): parameters, the waveguide model's parts, the step loops.

Parameters and defaults (`params`, `config`), the reflection filters (`reflection`), friction
(`friction`), body (`body`), the FFT convolvers (`fftconv`), end-filter lines and probes
(`lines`, `probe`), the compiled step loops (`kernel`), the moving bow (`moving`), the full
model (`full`), initial conditions (`initial`), and the simulators (`simulator`, `warmup`).
"""
