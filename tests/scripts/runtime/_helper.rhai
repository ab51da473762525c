//! A helper module for modules.rhai (a `_` name: not a test case itself).

// `export` makes a module-level value visible to importers.
export const SCALE = 3;

fn triple(x) {
    x * 3
}

fn norm(t) {
    t.square().sum().sqrt()
}
