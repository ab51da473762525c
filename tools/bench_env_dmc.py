"""dm_control side of `drive bench env`: control steps per second of one
suite task, without rendering and with a 64x64 frame each step.

Prints one JSON object: {"dm_control": version, "no_render": [steps per
wall-clock second, per repeat], "render": [...], "physics": [...], and the
same per CPU second of the process (all threads, llvmpipe's included) as
"no_render_cpu", "render_cpu" and "physics_cpu"}. "physics" is MuJoCo alone
through its Python bindings: the control written as `set_control` does, then
the calls of dm_control's legacy `physics.step` (mj_step2, mj_step n-1 times,
mj_step1) without the task, the observation or the invalid-state check; an
episode restarts where `env.step` would. Run by src/bench/env.rs with the
pinned venv:
    MUJOCO_GL=egl .deps/venv/bin/python tools/bench_env_dmc.py walker-walk 2000 500 5
"""
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from importlib.metadata import version  # noqa: E402
from dm_control import suite  # noqa: E402

PIXEL_CAMERA = {"quadruped": 2}


def rate(env, actions, size, camera):
    """(steps per wall-clock second, steps per CPU second of this process)."""
    env.reset()
    physics = env.physics
    start, cpu = time.perf_counter(), time.process_time()
    for a in actions:
        env.step(a)
        if size:
            physics.render(size, size, camera_id=camera)
    n = len(actions)
    return n / (time.perf_counter() - start), n / (time.process_time() - cpu)


def physics_rate(env, actions):
    """The MuJoCo share of `rate(env, actions, 0, _)`, same return value."""
    env.reset()
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    n = env._n_sub_steps  # noqa: SLF001 (control.Environment has no getter)
    rk4 = model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    cycle = int(np.ceil(env._step_limit)) + 1  # env.step resets on the call after the last
    start, cpu = time.perf_counter(), time.process_time()
    for i, a in enumerate(actions):
        if i % cycle == cycle - 1:
            env.reset()
            continue
        np.copyto(data.ctrl, a)
        if rk4:
            mujoco.mj_step(model, data, n)
        else:
            mujoco.mj_step2(model, data)
            if n > 1:
                mujoco.mj_step(model, data, n - 1)
        mujoco.mj_step1(model, data)
    k = len(actions)
    return k / (time.perf_counter() - start), k / (time.process_time() - cpu)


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
           "no_render": [], "render": [], "physics": [],
           "no_render_cpu": [], "render_cpu": [], "physics_cpu": []}
    for _ in range(repeats):
        wall, cpu = rate(env, actions, 0, camera)
        out["no_render"].append(wall)
        out["no_render_cpu"].append(cpu)
        wall, cpu = rate(env, actions[:render_steps], size, camera)
        out["render"].append(wall)
        out["render_cpu"].append(cpu)
        wall, cpu = physics_rate(env, actions)
        out["physics"].append(wall)
        out["physics_cpu"].append(cpu)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
