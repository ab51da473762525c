"""dm_control side of `drive bench env`: control steps per second of one
suite task, without rendering and with a 64x64 frame each step.

Prints one JSON object: {"dm_control": version, "no_render": [steps/s per
repeat], "render": [...]}. Run by src/bench/env.rs with the pinned venv:
    MUJOCO_GL=egl .deps/venv/bin/python tools/bench_env_dmc.py walker-walk 2000 500 5
"""
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np  # noqa: E402
from importlib.metadata import version  # noqa: E402
from dm_control import suite  # noqa: E402

PIXEL_CAMERA = {"quadruped": 2}


def rate(env, actions, size, camera):
    env.reset()
    physics = env.physics
    start = time.perf_counter()
    for a in actions:
        env.step(a)
        if size:
            physics.render(size, size, camera_id=camera)
    return len(actions) / (time.perf_counter() - start)


def main():
    task, steps, render_steps, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    size = int(sys.argv[5]) if len(sys.argv) > 5 else 64
    domain, name = task.split("-", 1)
    env = suite.load(domain, name, task_kwargs={"random": 0})
    spec = env.action_spec()
    rng = np.random.RandomState(0)
    actions = rng.uniform(spec.minimum, spec.maximum, size=(steps, spec.shape[0]))
    camera = PIXEL_CAMERA.get(domain, 0)
    # Warm up (GL context, caches) before timing.
    rate(env, actions[:50], size, camera)
    out = {"dm_control": version("dm-control"), "task": task,
           "no_render": [], "render": []}
    for _ in range(repeats):
        out["no_render"].append(rate(env, actions, 0, camera))
        out["render"].append(rate(env, actions[:render_steps], size, camera))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
