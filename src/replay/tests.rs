use super::*;

const SHAPE: [usize; 3] = [3, 4, 4];
const FRAME: usize = 48;

/// Fills `rb` with episodes of the given lengths. Every pixel of episode `e`
/// step `t` is `(e * 16 + t) % 256`, the reward is `t`, the action `[e, t]`,
/// so a batch shows where each value came from.
fn fill(rb: &mut ReplayBuffer, lengths: &[usize], first_id: usize) {
    for (k, &len) in lengths.iter().enumerate() {
        let e = first_id + k;
        for t in 0..len {
            let frame = vec![((e * 16 + t) % 256) as u8; FRAME];
            let action = [e as f32, t as f32];
            rb.add(Step {
                pixels: Some(Pixels {
                    data: &frame,
                    shape: SHAPE,
                }),
                proprio: Some(&[t as f32 * 0.5]),
                action: &action,
                reward: t as f32,
                discount: 1.0,
                first: t == 0,
                last: t + 1 == len,
            })
            .unwrap();
        }
    }
}

fn to_vec_f32(t: &tch::Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()
}

fn to_vec_u8(t: &tch::Tensor) -> Vec<u8> {
    Vec::<u8>::try_from(t.flatten(0, -1)).unwrap()
}

/// A batch's pixels and its four float tensors, flattened.
type FlatBatch = (Vec<u8>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

/// All tensors of a batch as flat vectors, to compare batches exactly.
fn flat(b: &Batch) -> FlatBatch {
    (
        to_vec_u8(&b.obs),
        to_vec_f32(&b.action),
        to_vec_f32(&b.reward),
        to_vec_f32(b.proprio.as_ref().unwrap()),
        to_vec_f32(&b.first),
    )
}

#[test]
fn never_samples_across_an_episode_boundary() {
    let mut rb = ReplayBuffer::new(10_000, 3).unwrap();
    fill(&mut rb, &[7, 12, 30, 4, 9], 0);
    let (b, l) = (64, 6);
    let batch = rb.sample(b, l).unwrap();
    // Batch-major: window j is row j, its step t at j * L + t.
    assert_eq!(batch.obs.size(), vec![64, 6, 3, 4, 4]);
    assert_eq!(batch.obs.kind(), tch::Kind::Uint8);
    assert_eq!(batch.proprio.as_ref().unwrap().size(), vec![64, 6, 1]);
    assert_eq!(batch.action.size(), vec![64, 6, 2]);
    assert_eq!(batch.reward.size(), vec![64, 6]);
    let action = to_vec_f32(&batch.action);
    let reward = to_vec_f32(&batch.reward);
    let first = to_vec_f32(&batch.first);
    let pixels = to_vec_u8(&batch.obs);
    for j in 0..b {
        let episode = action[j * l * 2];
        let start = reward[j * l];
        for t in 0..l {
            let row = j * l + t;
            assert_eq!(
                action[row * 2],
                episode,
                "window {j} changes episode at t={t}"
            );
            assert_eq!(
                reward[row],
                start + t as f32,
                "window {j} is not consecutive"
            );
            assert_eq!(first[row], if start + t as f32 == 0.0 { 1.0 } else { 0.0 });
            let expect = ((episode as usize * 16 + (start as usize + t)) % 256) as u8;
            assert!(pixels[row * FRAME..(row + 1) * FRAME]
                .iter()
                .all(|&p| p == expect));
        }
    }
    // Episode 3 has 4 steps: it can never hold a window of 6.
    for w in rb.sample_windows(500, l).unwrap() {
        assert_ne!(w.episode, 3);
        let len = rb.episode_lengths()[w.episode as usize];
        assert!(w.start + l <= len);
    }
    assert!(rb.sample(1, 31).is_err(), "no episode holds 31 steps");
}

#[test]
fn windows_are_uniform_over_valid_starts() {
    let mut rb = ReplayBuffer::new(10_000, 11).unwrap();
    fill(&mut rb, &[5, 10], 0);
    // L=5: episode 0 has 1 start, episode 1 has 6; expect ~1/7 from episode 0.
    let n = 7000;
    let from_first = rb
        .sample_windows(n, 5)
        .unwrap()
        .iter()
        .filter(|w| w.episode == 0)
        .count();
    assert!(
        (800..1200).contains(&from_first),
        "episode 0 drew {from_first} of {n}"
    );
}

#[test]
fn fifo_evicts_whole_oldest_episodes() {
    let mut rb = ReplayBuffer::new(25, 0).unwrap();
    fill(&mut rb, &[10, 10], 0);
    assert_eq!((rb.len(), rb.num_episodes()), (20, 2));
    fill(&mut rb, &[10], 2);
    // 30 > 25: the oldest whole episode goes, nothing else.
    assert_eq!(rb.episode_lengths(), vec![10, 10]);
    assert_eq!(rb.len(), 20);
    let ids: Vec<u64> = rb
        .sample_windows(200, 3)
        .unwrap()
        .iter()
        .map(|w| w.episode)
        .collect();
    assert!(
        ids.iter().all(|&id| id == 1 || id == 2),
        "evicted episode 0 sampled"
    );
    assert_eq!(rb.steps_added(), 30);
    // An episode longer than the capacity stays (the newest is never evicted).
    fill(&mut rb, &[40], 3);
    assert_eq!(rb.episode_lengths(), vec![40]);
}

#[test]
fn sampling_is_reproducible_under_a_seed_and_rng_state() {
    let make = |seed| {
        let mut rb = ReplayBuffer::new(1000, seed).unwrap();
        fill(&mut rb, &[20, 15, 30], 0);
        rb
    };
    let (mut a, mut b, mut c) = (make(5), make(5), make(6));
    assert_eq!(
        flat(&a.sample(8, 4).unwrap()),
        flat(&b.sample(8, 4).unwrap())
    );
    assert_ne!(
        a.sample_windows(8, 4).unwrap(),
        c.sample_windows(8, 4).unwrap()
    );
    let state = a.rng_state();
    let next = a.sample_windows(8, 4).unwrap();
    c.set_rng_state(state);
    assert_eq!(c.sample_windows(8, 4).unwrap(), next);
}

#[test]
fn memory_is_the_raw_bytes_per_step() {
    let mut rb = ReplayBuffer::new(1000, 0).unwrap();
    fill(&mut rb, &[10, 7], 0);
    let spec = rb.spec().unwrap().clone();
    // 48 pixel bytes + 4 * (2 action + reward + discount + 1 proprio).
    assert_eq!(spec.bytes_per_step(true), 48 + 4 * 5);
    assert_eq!(rb.memory_bytes(), rb.len() * spec.bytes_per_step(true));
    let walker = StepSpec {
        pixel_shape: Some([3, 64, 64]),
        proprio_dim: None,
        action_dim: 6,
    };
    assert_eq!(walker.bytes_per_step(true), 12_320);
    assert_eq!(walker.bytes_per_step(false), 32);
}

#[test]
fn disk_store_round_trip_matches_memory() {
    let dir = tempdir("disk-store");
    let mut mem = ReplayBuffer::new(40, 9).unwrap();
    let mut disk = ReplayBuffer::with_disk(40, 9, dir.join("store")).unwrap();
    for rb in [&mut mem, &mut disk] {
        fill(rb, &[12, 9, 15, 11], 0);
        fill(rb, &[6], 4); // leaves episode 4 open (no last step)
    }
    // Still open: continue it on both.
    assert_eq!(mem.episode_lengths(), disk.episode_lengths());
    assert_eq!(
        disk.memory_bytes(),
        disk.len() * disk.spec().unwrap().bytes_per_step(false)
    );
    for _ in 0..3 {
        assert_eq!(
            flat(&mem.sample(10, 5).unwrap()),
            flat(&disk.sample(10, 5).unwrap())
        );
    }
    // Evicted episodes' files are gone; stored ones are there.
    let files = std::fs::read_dir(dir.join("store"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name() != store::STORE_MARKER)
        .count();
    assert_eq!(files, disk.num_episodes());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn save_load_round_trip_memory_and_disk() {
    let dir = tempdir("save-load");
    for use_disk in [false, true] {
        let tag = if use_disk { "disk" } else { "mem" };
        let mut rb = if use_disk {
            ReplayBuffer::with_disk(100, 4, dir.join(format!("{tag}-store"))).unwrap()
        } else {
            ReplayBuffer::new(100, 4).unwrap()
        };
        fill(&mut rb, &[12, 9, 15], 0);
        // An open episode, 5 steps in.
        for t in 0..5 {
            let frame = vec![200 + t as u8; FRAME];
            rb.add(Step {
                pixels: Some(Pixels {
                    data: &frame,
                    shape: SHAPE,
                }),
                proprio: Some(&[0.0]),
                action: &[3.0, t as f32],
                reward: t as f32,
                discount: 1.0,
                first: t == 0,
                last: false,
            })
            .unwrap();
        }
        rb.sample(3, 4).unwrap();
        let save = dir.join(format!("{tag}-save"));
        let files = rb.save(&save).unwrap();
        assert_eq!(files.last().unwrap().path, "replay.json");
        assert!(
            rb.save(&save).is_err(),
            "a second save into the same folder must be refused"
        );
        let restore_store = dir.join(format!("{tag}-restored"));
        let mut back =
            ReplayBuffer::load(&save, use_disk.then_some(restore_store.as_path()), true).unwrap();
        assert_eq!(back.episode_lengths(), rb.episode_lengths());
        assert_eq!(back.rng_state(), rb.rng_state());
        assert_eq!(back.steps_added(), rb.steps_added());
        assert_eq!(
            flat(&back.sample(6, 4).unwrap()),
            flat(&rb.sample(6, 4).unwrap())
        );
        // Both continue the open episode identically.
        for b in [&mut rb, &mut back] {
            let frame = vec![250u8; FRAME];
            b.add(Step {
                pixels: Some(Pixels {
                    data: &frame,
                    shape: SHAPE,
                }),
                proprio: Some(&[0.0]),
                action: &[3.0, 5.0],
                reward: 5.0,
                discount: 0.0,
                first: false,
                last: true,
            })
            .unwrap();
        }
        assert_eq!(
            flat(&back.sample(20, 6).unwrap()),
            flat(&rb.sample(20, 6).unwrap())
        );
        // The save still verifies after the live buffer appended to its episode.
        ReplayBuffer::load(&save, None, true).unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn corrupted_save_is_refused_with_the_file_named() {
    let dir = tempdir("corrupt");
    let mut rb = ReplayBuffer::new(100, 1).unwrap();
    fill(&mut rb, &[8, 8], 0);
    rb.save(&dir.join("save")).unwrap();
    let victim = dir
        .join("save/replay-pixels")
        .join(store::episode_file_name(1));
    let mut bytes = std::fs::read(&victim).unwrap();
    bytes[3] ^= 0xff;
    std::fs::write(&victim, bytes).unwrap();
    let err = ReplayBuffer::load(&dir.join("save"), None, true)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ep-0000000001.u8") && err.contains("corrupted"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_steps_are_refused_clearly() {
    let mut rb = ReplayBuffer::new(100, 1).unwrap();
    let frame = vec![0u8; FRAME];
    let px = Some(Pixels {
        data: &frame,
        shape: SHAPE,
    });
    let step = |first, action: &'static [f32]| Step {
        pixels: px,
        proprio: None,
        action,
        reward: 0.0,
        discount: 1.0,
        first,
        last: false,
    };
    let err = rb.add(step(false, &[0.0])).unwrap_err().to_string();
    assert!(err.contains("first"), "{err}");
    rb.add(step(true, &[0.0])).unwrap();
    let err = rb.add(step(false, &[0.0, 1.0])).unwrap_err().to_string();
    assert!(err.contains("action has 2 values"), "{err}");
    let mut nan = step(false, &[0.0]);
    nan.reward = f32::NAN;
    assert!(rb.add(nan).unwrap_err().to_string().contains("NaN"));
    let small = vec![0u8; 12];
    let mut wrong = step(false, &[0.0]);
    wrong.pixels = Some(Pixels {
        data: &small,
        shape: [3, 2, 2],
    });
    assert!(rb.add(wrong).unwrap_err().to_string().contains("shape"));
}

#[test]
fn hwc_to_chw_moves_channels_first() {
    // 1x2 image, pixel (0,0) = [1,2,3], (0,1) = [4,5,6].
    assert_eq!(
        hwc_to_chw(&[1, 2, 3, 4, 5, 6], 1, 2, 3),
        vec![1, 4, 2, 5, 3, 6]
    );
}

/// A fresh folder under the system temp dir, unique per test and process.
pub(crate) fn tempdir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-replay-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A disk store takes only a new or empty folder, or one it made (it holds
/// the marker): it deletes stale `ep-*.u8` files, so a folder of someone
/// else's files is refused and left as it was.
#[test]
fn disk_store_refuses_a_folder_it_did_not_make() {
    let dir = tempdir("marker");
    let foreign = dir.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("ep-0000000000.u8"), b"precious").unwrap();
    std::fs::write(foreign.join("notes.txt"), b"mine").unwrap();
    let err = format!(
        "{:#}",
        ReplayBuffer::with_disk(10, 0, &foreign).unwrap_err()
    );
    assert!(
        err.contains("was not made by a replay buffer") && err.contains("ep-0000000000.u8"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(foreign.join("ep-0000000000.u8")).unwrap(),
        b"precious"
    );
    // A new folder becomes a store; reopened, its stale files go once it writes.
    let store = dir.join("store");
    let mut rb = ReplayBuffer::with_disk(100, 0, &store).unwrap();
    assert!(store.join(store::STORE_MARKER).exists());
    fill(&mut rb, &[4, 4], 0);
    drop(rb);
    let mut rb = ReplayBuffer::with_disk(100, 0, &store).unwrap();
    assert!(
        store.join("ep-0000000001.u8").exists(),
        "kept until the first write"
    );
    fill(&mut rb, &[3], 0);
    assert!(
        !store.join("ep-0000000001.u8").exists(),
        "stale file removed"
    );
    assert_eq!(rb.episode_lengths(), vec![3]);
    let _ = std::fs::remove_dir_all(&dir);
}
