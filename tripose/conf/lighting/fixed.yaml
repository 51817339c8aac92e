# The renderer's fixed light everywhere: a lamp on the camera plus ambient (tripose/render/settings.py).
sets: []
