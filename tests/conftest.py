import os

# Headless rendering and no network, before anything imports mujoco or huggingface_hub.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
