//! Small helpers shared by scripts: `import "util" as util;`

/// The mean of an array of numbers (0.0 for an empty array).
fn mean(xs) {
    if xs.is_empty() { return 0.0; }
    let total = 0.0;
    for x in xs { total += x; }
    total / xs.len()
}

/// Linear interpolation from `start` to `end` as `frac` goes 0 -> 1 (clamped),
/// e.g. a learning-rate or exploration schedule.
fn linear_schedule(start, end, frac) {
    let f = if frac < 0.0 { 0.0 } else if frac > 1.0 { 1.0 } else { frac };
    start + (end - start) * f
}

/// An exponential moving average step: `alpha * x + (1 - alpha) * prev`;
/// `prev == ()` starts the average at `x`.
fn ema(prev, x, alpha) {
    if prev == () { x } else { alpha * x + (1.0 - alpha) * prev }
}

/// Seconds as a short human string: `59s`, `12m05s`, `3h20m`.
fn format_duration(secs) {
    let s = secs.to_int();
    if s < 60 { return `${s}s`; }
    if s < 3600 {
        let r = s % 60;
        return `${s / 60}m${if r < 10 { "0" } else { "" }}${r}s`;
    }
    let m = (s % 3600) / 60;
    `${s / 3600}h${if m < 10 { "0" } else { "" }}${m}m`
}
