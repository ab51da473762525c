// max-operations: 100000
// expect-error: the script exceeded its operation limit of 100000 operations
// expect-error: --> tests/scripts/runtime/runaway_loop.rhai:
// A loop that never ends is stopped by the sandbox's operation limit.
let i = 0;
loop {
    i += 1;
}
