// The random policy's return on DMC tasks: the floor the suites' tables put
// beside each method. Uniform actions in [-1, 1], held for `action_repeat`
// env steps (PlaNet's repeat per domain with `--set repeat=planet`, as
// scripts/pixels.rhai; else `--set repeat=2`, mini.rhai's), 1000 env steps
// an episode. The return does not depend on the observation, so no frame is
// rendered. Writes random_policy.md (mean [95% bootstrap CI] over the
// episodes, `seeds` x `episodes` of them) into the run folder.
//
//   drive run scripts/random_policy.rhai --set repeat=planet
//   drive run scripts/random_policy.rhai --set repeat=2 --set tasks=walker-walk,cheetah-run
let repeat_rule = setting("repeat", "planet");
let seeds = setting("seeds", 5);
let episodes = setting("episodes", 2);
let names = setting("tasks", "cartpole-swingup,reacher-easy,ball_in_cup-catch,cheetah-run,finger-spin,walker-walk").split(",");
if seeds < 1 || episodes < 1 { throw `random_policy: seeds and episodes must be at least 1 (got ${seeds}, ${episodes})`; }

/// PlaNet's action repeat by domain (the DMControl-100k convention).
fn planet_repeat(task) {
    switch task.split("-")[0] {
        "cartpole" => 8,
        "reacher" | "cheetah" | "ball_in_cup" => 4,
        _ => 2,
    }
}

let rows = `| task | action repeat | random policy return, mean [95% CI] over ${seeds * episodes} episodes |` + "\n|---|---|---|\n";
let result = #{};
for task in names {
    let repeat = if repeat_rule == "planet" { planet_repeat(task) } else { parse_int(repeat_rule) };
    let e = env(task, #{ pixels: false, action_repeat: repeat, seed: 0 });
    let returns = [];
    for s in 0..seeds {
        let r = rng(1000 + s);
        for k in 0..episodes {
            e.seed(s * 1000 + k);
            let ts = e.reset();
            let total = 0.0;
            let steps = 0;
            while !ts.last && steps < 1000 {
                ts = e.step(r.uniform([e.action_dim], -1.0, 1.0));
                total += ts.reward;
                steps += repeat;
            }
            returns.push(total);
        }
    }
    let ci = bootstrap_ci(returns, #{ seed: 0 });
    result[task] = ci;
    rows += `| ${task} | ${repeat} | ${(ci.mean * 10.0).round() / 10.0} [${(ci.lo * 10.0).round() / 10.0}, ${(ci.hi * 10.0).round() / 10.0}] |` + "\n";
}
let md = `${run_dir()}/random_policy.md`;
write_text(md, `# The random policy (uniform actions), repeat ${repeat_rule}` + "\n\n" + rows);
print(rows);
result
