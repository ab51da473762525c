fn main() {
    let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
    println!("{}", t.sum(tch::Kind::Float).double_value(&[]));
    println!("mujoco {}", unsafe { mujoco_rs::mujoco_c::mj_version() });
    let m = mujoco_rs::wrappers::mj_model::MjModel::from_xml(".deps/dmc_suite/walker.xml").unwrap();
    let _ = m;
    println!("walker ok");
}
