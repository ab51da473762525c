// The replay never samples a window across an episode boundary, keeps pixels
// uint8 once and hands them out as uint8 (batch-major), and samples reproducibly.

// Episodes of different lengths; the reward of step t of episode k is
// 1000 k + t, so a window's rewards show where it came from.
fn fill(rb, lengths, pixels) {
    let k = 0;
    for n in lengths {
        for t in 0..n {
            let obs = if pixels { full([3, 2, 2], (k * 10 + t) % 250).to("uint8") } else { full([4], 1000.0 * k + t) };
            let step = #{ obs: obs, reward: 1000.0 * k + t, discount: 1.0, first: t == 0, last: t == n - 1 };
            rb.add(step, [0.5 * t, -0.5]);
        }
        k += 1;
    }
}

let rb = replay(#{ capacity: 1000, seed: 3 });
fill(rb, [5, 12, 7, 30, 9], false);
assert(rb.len == 63, `len ${rb.len}`);
assert(rb.episodes == 5, `episodes ${rb.episodes}`);
assert(rb.bytes_per_step == 4 * (2 + 2 + 4), `bytes/step ${rb.bytes_per_step}`);

let L = 7;
let b = rb.sample(200, L);
assert(b.obs.shape == [200, L, 4], `obs shape ${b.obs.shape}`);
assert(b.action.shape == [200, L, 2], `action shape ${b.action.shape}`);
assert(b.reward.shape == [200, L], `reward shape ${b.reward.shape}`);
let rewards = b.reward.to_array();
let firsts = b.first.to_array();
for i in 0..200 {
    let row = rewards[i];
    let k = (row[0] / 1000.0).floor();
    for t in 0..L {
        // Same episode, consecutive steps: no window crosses a boundary.
        assert_close(row[t], row[0] + t, 1e-3);
        assert((row[t] / 1000.0).floor() == k, `window ${i} crosses episodes: ${row}`);
        let is_reset = (row[t] - 1000.0 * k) < 0.5;
        assert((firsts[i][t] > 0.5) == is_reset, `first flag wrong in window ${i}: ${firsts[i]}`);
    }
}
// Episode 0 has 5 steps: windows of 7 never come from it.
for w in rb.sample_windows(500, L) {
    assert(w.episode != 0, "a 5-step episode cannot hold a 7-step window");
    assert(w.start + w.len <= rb.episode_lengths[w.episode], `window ${w} overruns its episode`);
}
// Longer than every episode: a clear error.
assert_err(|| rb.sample(1, 31), "longest has 30");

// The reset step stores a zero action; later steps the action given.
let sb = rb.sample(50, 12);
let acts = sb.action.to_array();
let fl = sb.first.to_array();
let rw = sb.reward.to_array();
for i in 0..50 {
    for t in 0..12 {
        let step = rw[i][t] - 1000.0 * (rw[i][t] / 1000.0).floor();
        let want = if fl[i][t] > 0.5 { 0.0 } else { 0.5 * step };
        assert_close(acts[i][t][0], want, 1e-5);
    }
}

// Reproducible: the same seed gives the same windows.
let r1 = replay(#{ capacity: 1000, seed: 11 });
let r2 = replay(#{ capacity: 1000, seed: 11 });
fill(r1, [20, 20], false);
fill(r2, [20, 20], false);
assert_eq(r1.sample_windows(10, 5).map(|w| w.start), r2.sample_windows(10, 5).map(|w| w.start));

// Pixels: uint8 in, uint8 out (batch-major); the world model maps them to
// x/255 - 0.5 in its own preprocessing.
let px = replay(#{ capacity: 100, seed: 1 });
fill(px, [6, 6], true);
assert(px.bytes_per_step == 12 + 4 * (2 + 2), `pixel bytes/step ${px.bytes_per_step}`);
let pb = px.sample(4, 6);
assert(pb.obs.dtype == "uint8", pb.obs.dtype);
assert(pb.obs.shape == [4, 6, 3, 2, 2], `${pb.obs.shape}`);
let r = pb.reward.to_array();
let o = pb.obs.float().to_array();
for i in 0..4 {
    let k = (r[i][0] / 1000.0).floor();
    for t in 0..6 {
        assert_close(o[i][t][0][0][0], ((k * 10 + t) % 250).to_float(), 0.0);
    }
}

// FIFO: whole oldest episodes go beyond the capacity.
let small = replay(#{ capacity: 25, seed: 1 });
fill(small, [10, 10, 10], false);
assert(small.len == 20 && small.episodes == 2, `${small}`);

// Bad input is a clear error.
assert_err(|| replay(#{ capacity: 0 }), "capacity");
assert_err(|| replay(#{ capcity: 10 }), "unknown option");
let bad = replay(#{ capacity: 10 });
assert_err(|| bad.add(#{ obs: full([4], 0.0), reward: 0.0, discount: 1.0, first: false, last: false }, [0.0]), "not marked first");
assert_err(|| bad.add(#{ obs: full([4], 0.0) }, [0.0]), "no `first`");
