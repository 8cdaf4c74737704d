//! Smallest check that the MuJoCo library links and runs: drops a box for 1000 steps.
fn main() {
    let m = mujoco_rs::wrappers::mj_model::MjModel::from_xml_string(
        r#"<mujoco><worldbody><body pos="0 0 1"><freejoint/><geom type="box" size=".1 .1 .1"/></body><geom type="plane" size="1 1 .1"/></worldbody></mujoco>"#,
    ).expect("model");
    let mut d = m.make_data();
    for _ in 0..1000 {
        d.step();
    }
    println!("z = {:?}", d.qpos()[2]);
}
