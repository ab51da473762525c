// Sizes a script gives are checked before anything is allocated: a huge or
// overflowing size is an error naming the function and the size, never an
// abort in the allocator or a panic. The fixtures run with a limit of 2^26
// elements on one tensor (--max-tensor-elements).
let huge = 1 << 62;

// Constructors.
assert_err(|| zeros([huge, huge]), "zeros: shape");
assert_err(|| zeros([100000, 100000]), "zeros: shape [100000, 100000] has 10000000000 elements");
assert_err(|| zeros([3, -2]), "negative size -2");
assert_err(|| ones([huge, 4], "float64"), "ones: shape");
assert_err(|| randn([1000000, 1000000]), "randn: shape");
assert_err(|| rand([1000000, 1000000]), "rand: shape");
assert_err(|| full([huge], 1.0), "full: shape");
assert_err(|| full([1000000, 1000000], 3), "full: shape");
assert_err(|| arange(huge), "arange(0, 4611686018427387904, 1)");
assert_err(|| arange(-huge, huge), "arange:");
assert_err(|| arange(0, 10, 0), "step must not be 0");
assert_err(|| arange(0.0, 1e300, 1.0), "arange:");
assert_err(|| arange(0.0, 1.0, 0.0), "arange:");
assert_err(|| linspace(0.0, 1.0, huge), "linspace: shape");
assert_err(|| linspace(0.0, 1.0, -1), "linspace: shape [-1] has a negative size");
assert_err(|| eye(1000000), "eye: shape [1000000, 1000000]");
assert_err(|| rng(0).uniform([1000000, 1000000], -1.0, 1.0), "rng.uniform: shape");
assert_err(|| rng(0).uniform([huge, huge, huge], -1.0, 1.0), "rng.uniform: shape");

// Ops whose result outgrows their inputs.
let col = zeros([20000, 1]);
let row = zeros([1, 100000]);
assert_err(|| col.matmul(row), "matmul: the product of [20000, 1] and [1, 100000]");
assert_err(|| col + row, "add: the broadcast of [20000, 1] and [1, 100000]");
assert_err(|| col * row, "mul:");
assert_err(|| col - row, "sub:");
assert_err(|| col / row, "div:");
assert_err(|| col < row, "lt:");
assert_err(|| maximum(col, row), "maximum:");
assert_err(|| where(col > 0.0, col, row), "where:");
assert_err(|| col.pow(row), "pow:");
assert_err(|| zeros([1]).expand([huge]), "expand: shape");
assert_err(|| zeros([1, 3]).expand([100000000, -1]), "expand: shape [100000000, 3]");
let big = zeros([1 << 25]);
assert_err(|| cat([big, big, big], 0), "cat: the join of 3 tensors has 100663296 elements");
assert_err(|| stack([big, big, big], 0), "stack:");
assert_err(|| tensor([big, big, big]), "tensor:");
assert_err(|| zeros([1, 1000]).index_select(0, zeros([100000], "int64")), "index_select: shape [100000, 1000]");
assert_err(|| zeros([2000, 1000]).to_array(), "to_array: the result would be an array of 2000000 items");

// Within the limit everything still works.
assert((col + zeros([1, 100])).shape == [20000, 100], "broadcast");
assert(zeros([2, 3]).matmul(zeros([3, 4])).shape == [2, 4], "matmul");
assert(zeros([1, 3]).expand([5, -1]).shape == [5, 3], "expand");
assert(arange(0, 10, 3).shape == [4], "arange");
assert(arange(10, 0, -3).shape == [4], "arange down");
assert(arange(0, 0).shape == [0], "empty arange");
assert(linspace(0.0, 1.0, 5).shape == [5], "linspace");
assert(zeros([0, 5]).shape == [0, 5], "empty");

// Replay batches.
let rb = replay(#{ capacity: 100 });
for t in 0..5 {
    rb.add(#{ obs: zeros([4]), reward: 0.0, discount: 1.0, first: t == 0, last: t == 4 }, [0.0]);
}
assert_err(|| rb.sample(1000000000000, 2), "rb.sample: a batch of B=1000000000000 by L=2 steps");
assert_err(|| rb.sample(huge, huge), "rb.sample: a batch of");
assert_err(|| rb.sample_windows(1000000000000, 2), "rb.sample_windows:");
assert_err(|| rb.sample_windows(2000000, 2), "rb.sample_windows: the result would be an array");
assert(rb.sample(3, 2).obs.shape == [3, 2, 4], "a small batch");

// Models, imagination and environments.
assert_err(|| world_model(#{ obs: "vector", obs_dim: 4, action_dim: 1, units: 1000000 }), "world_model: a network with 3 layers of up to 1000000 units");
assert_err(|| world_model(#{ obs: "vector", obs_dim: huge, action_dim: 1 }), "world_model:");
assert_err(|| world_model(#{ obs: "vector", obs_dim: 4, action_dim: 1, layers: huge }), "world_model:");
let wm = world_model(#{ obs: "vector", obs_dim: 4, action_dim: 1, stoch: 4, belief: 8, hidden: 8, units: 8, layers: 1 });
assert_err(|| wm.init_state(huge), "wm.init_state: shape");
assert_err(|| agent(wm, #{ units: 1000000 }), "agent: a network");
let ag = agent(wm, #{ units: 8, layers: 1, horizon: 3 });
let starts = wm.init_state(2);
assert_err(|| ag.imagine(wm, starts, huge), "agent.imagine: imagining H=4611686018427387904 steps");
ag.horizon = 1 << 40;
assert_err(|| ag.behavior_step(wm, starts), "agent.behavior_step: imagining");
ag.horizon = 3;
assert(ag.imagine(wm, starts, 2).actions.shape == [2, 2, 1], "a small imagination");
assert_err(|| env("cartpole-swingup", #{ size: 1000000 }), "env: shape [3, 1000000, 1000000]");
assert_err(|| envs("cartpole-swingup", 1000000, #{}), "envs: n must be at most 4096");
assert_err(|| env("cartpole-swingup", #{ pixels: false }).render(1000000, 1000000, 0), "render: shape");

// Number arguments libtorch would refuse (tch panics on those errors, so
// they are checked first).
assert_err(|| full([2], 1e300), "full: 1e300 does not fit the float32");
assert_err(|| arange(10, 0), "arange: step 1 leads away from end 0");
assert_err(|| arange(0.0, 10.0, -1.0), "leads away");
assert_err(|| linspace(0.0, 1e300, 3), "linspace: 1e300 does not fit");
assert_err(|| zeros([2]).clamp_min(1e300), "clamp_min:");
assert_err(|| zeros([2], "int64").clamp(0.0, 1e300), "clamp:");
assert_err(|| zeros([2], "float16").clamp_max(1e6), "clamp_max:");
assert_err(|| zeros([2], "int32").clamp(0, 1 << 40), "clamp: 1.099511627776e12 does not fit the int32");
assert_err(|| arange(3).pow(-1), "cannot be raised to a negative int power");
assert_err(|| arange(3) ** -2, "negative int power");
assert(arange(3).pow(-1.0).dtype == "float32", "a float power of ints");
assert(zeros([2], "uint8").clamp(0.0, 300.0).shape == [2], "clamp within float32");
assert(arange(0.0, 1.0, 0.25).shape == [4], "float arange");
assert(zeros([1]).expand([4]).clone().shape == [4], "clone");
