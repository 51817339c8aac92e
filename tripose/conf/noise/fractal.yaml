# Octaves of gradient noise behind the training anchors, in colour and depth.
_target_: tripose.augment.noises.FractalNoise
base_cells: 2     # lattice cells of the first octave
octaves: 4        # each doubles the frequency
gain: 0.5         # amplitude factor per octave
min_span: 0.05    # smallest value range per plane after the random contrast stretch
# perlin: gradient noise on a square lattice (separable: two GEMMs per batch). simplex: on a
# triangular lattice, the basis the paper names; the same octaves, slower. Their spectra and a
# training with each are compared in docs/design-decisions.md ("Fractal noise: Perlin or simplex").
basis: perlin
# Fresh octave fields for every background by default, as in the paper. bank: 2 keeps two batches'
# worth and redraws a quarter batch per step (the noise 17.5 -> 10 ms per 300), but it changes
# training (toy set, 15 epochs: static margin reached 0.98 val classification in 11 epochs with
# it and not at all without; dynamic in 8 with it, 9 without), so it stays an option.
bank: 0
refresh: 0.25     # with bank > 0: share of a batch's fields redrawn every step
# The octaves' GEMMs in bfloat16 where oneDNN runs it natively (AVX-512 / AMX CPUs), else float32:
# background values move by 0.0004 on average (0.0056 at most) and the batch is ~3 ms faster.
gemm_dtype: auto
seed: ${seed}
