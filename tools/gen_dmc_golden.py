"""Writes the dm_control parity fixtures under tests/fixtures/dmc/.

For every task: dm_control's own reset (seeded), the physics state and the
model fields that reset randomises, a fixed action sequence (partly out of
the action bounds, to pin down how those are handled), the per-step reward,
discount and observations, a few 64x64 frames as PNG, the task's specs, and
statistics of many resets (for the Rust reset-distribution tests).

Run with the pinned venv laid out by tools/setup.sh:
    MUJOCO_GL=egl .deps/venv/bin/python tools/gen_dmc_golden.py [task ...]

`--resets` writes only `resets/<task>.json`: the raw qpos, qvel and drawn
model fields of RESET_SAMPLES dm_control resets (the stream the statistics
come from), for the two-sample tests of tests/dmc_reset.rs.
"""
import json
import os
import pathlib
import sys
import zlib
import struct

os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

TASKS = [
    "walker-stand", "walker-walk", "walker-run", "cheetah-run",
    "cartpole-balance", "cartpole-swingup", "pendulum-swingup",
    "reacher-easy", "reacher-hard",
    "finger-spin", "finger-turn_easy", "finger-turn_hard",
    "ball_in_cup-catch", "quadruped-walk", "quadruped-run",
]
STEPS = 240             # replayed control steps
OBS_EVERY = 1           # observations recorded every this many steps (every step)
FRAME_STEPS = (0, 120, 240)
SEED = 7
# Sparse-reward tasks whose seed-7 run never pays: seeds (for the reset and
# the actions) found by search so that the replay earns nonzero rewards.
TASK_SEED = {"pendulum-swingup": 14, "ball_in_cup-catch": 14,
             "finger-turn_hard": 3, "finger-spin": 6}
RESET_SAMPLES = 200     # resets for the distribution statistics
PIXEL_CAMERA = {"quadruped": 2}
# Model fields that a reset draws at random (recorded so the replay can
# restore them); deterministic edits are redone by the Rust task itself.
RANDOM_MODEL_FIELDS = {
    "reacher": [("geom_pos", "target")],
    "finger": [("site_pos", "target")],
}
# Reset statistics of these (field, name) model entries besides qpos/qvel.
STAT_MODEL_FIELDS = RANDOM_MODEL_FIELDS

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests/fixtures/dmc"


def write_png(path, rgb):
    """Minimal RGB8 PNG writer (no third-party imaging package needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))
    def chunk(tag, data):
        body = tag + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    path.write_bytes(png)


def flat(x):
    return [float(v) for v in np.asarray(x, dtype=np.float64).ravel()]


def model_field(physics, field, name):
    return flat(getattr(physics.named.model, field)[name])


def state_of(physics):
    d = physics.data
    return {"time": float(d.time), "qpos": flat(d.qpos), "qvel": flat(d.qvel),
            "act": flat(d.act), "qacc_warmstart": flat(d.qacc_warmstart)}


def actions_for(spec, rng):
    lo, hi = spec.minimum, spec.maximum
    span = hi - lo
    # 15% beyond each bound, rounded to 3 decimals so that the JSON values
    # are read back bit-identically.
    a = rng.uniform(lo - 0.15 * span, hi + 0.15 * span, size=(STEPS, len(lo)))
    return np.round(a, 3)


def reset_rows(domain, task, fields):
    """Each entry's values over RESET_SAMPLES seeded resets."""
    env = suite.load(domain, task, task_kwargs={"random": SEED + 1000})
    rows = {"qpos": [], "qvel": []}
    for f, n in fields:
        rows[f"{f}:{n}"] = []
    for _ in range(RESET_SAMPLES):
        env.reset()
        p = env.physics
        rows["qpos"].append(flat(p.data.qpos))
        rows["qvel"].append(flat(p.data.qvel))
        for f, n in fields:
            rows[f"{f}:{n}"].append(model_field(p, f, n))
    return rows


def reset_stats(domain, task, fields):
    rows = reset_rows(domain, task, fields)
    out = {}
    for k, v in rows.items():
        v = np.asarray(v)
        out[k] = {"mean": flat(v.mean(0)), "std": flat(v.std(0)),
                  "min": flat(v.min(0)), "max": flat(v.max(0))}
    return {"samples": RESET_SAMPLES, "fields": out}


def generate(name):
    domain, task = name.split("-", 1)
    seed = TASK_SEED.get(name, SEED)
    env = suite.load(domain, task, task_kwargs={"random": seed})
    camera = PIXEL_CAMERA.get(domain, 0)
    fields = RANDOM_MODEL_FIELDS.get(domain, [])
    ts = env.reset()
    physics = env.physics
    spec = env.action_spec()
    fixture = {
        "task": name,
        "dm_control": "1.0.50",
        "seed": seed,
        "control_timestep": float(env.control_timestep()),
        "physics_timestep": float(physics.timestep()),
        "step_limit": float(env._step_limit),
        "action_minimum": flat(spec.minimum),
        "action_maximum": flat(spec.maximum),
        "observation_spec": [[k, list(v.shape)] for k, v in env.observation_spec().items()],
        "pixel_camera": camera,
        "state": state_of(physics),
        "model_fields": [[f, n, model_field(physics, f, n)] for f, n in fields],
        "obs_every": OBS_EVERY,
        "observations": {},
        "frames": {},
    }
    frame_dir = OUT / name
    frame_dir.mkdir(parents=True, exist_ok=True)

    def record(step, ts):
        if step % OBS_EVERY == 0:
            fixture["observations"][str(step)] = [[k, flat(v)] for k, v in ts.observation.items()]
        if step in FRAME_STEPS:
            rgb = physics.render(64, 64, camera_id=camera)
            fname = f"frame_{step:03d}.png"
            write_png(frame_dir / fname, rgb)
            fixture["frames"][str(step)] = f"{name}/{fname}"

    record(0, ts)
    actions = actions_for(spec, np.random.RandomState(seed))
    rewards, discounts, last = [], [], []
    for i, a in enumerate(actions, start=1):
        ts = env.step(a)
        rewards.append(float(ts.reward))
        discounts.append(float(ts.discount))
        last.append(bool(ts.last()))
        record(i, ts)
    fixture["actions"] = [[float(x) for x in a] for a in actions]
    fixture["rewards"] = rewards
    fixture["discounts"] = discounts
    fixture["last"] = last
    fixture["reset_stats"] = reset_stats(domain, task, STAT_MODEL_FIELDS.get(domain, []))
    (OUT / f"{name}.json").write_text(json.dumps(fixture, separators=(",", ":")))
    print(f"{name}: {STEPS} steps, reward sum {sum(rewards):.3f}")


def write_reset_samples(name):
    domain, task = name.split("-", 1)
    rows = reset_rows(domain, task, STAT_MODEL_FIELDS.get(domain, []))
    # Nine significant digits: ample for distribution tests, half the bytes.
    fields = {k: [[float(f"{x:.9g}") for x in row] for row in v] for k, v in rows.items()}
    out = {"task": name, "dm_control": "1.0.50", "seed": SEED + 1000,
           "samples": RESET_SAMPLES, "fields": fields}
    (OUT / "resets").mkdir(parents=True, exist_ok=True)
    (OUT / "resets" / f"{name}.json").write_text(json.dumps(out, separators=(",", ":")))
    print(f"{name}: {RESET_SAMPLES} resets")


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    args = sys.argv[1:]
    resets_only = "--resets" in args
    names = [a for a in args if a != "--resets"] or TASKS
    for name in names:
        if resets_only:
            write_reset_samples(name)
        else:
            generate(name)
            write_reset_samples(name)
