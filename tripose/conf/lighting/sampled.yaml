# One sampled light per rendered view of the listed sets (tripose/render/lighting.py): near the
# camera axis with probability p_headlight, else around the overhead light (the object's +z),
# with uniform intensity, ambient level and specular (metallic, roughness) factors.
sets: [train]          # train | db | val
p_headlight: 0.3
headlight_tilt: 30.0   # degrees from the view axis
max_tilt: 60.0         # degrees from the overhead direction
intensity: [1.5, 4.5]  # the fixed lamp is 3.0
ambient: [0.15, 0.5]   # the fixed level is 0.35
metallic: [0.0, 0.4]   # pyrender's default for vertex colours is 0.2
roughness: [0.4, 1.0]  # ... and 0.8
seed: ${seed}
