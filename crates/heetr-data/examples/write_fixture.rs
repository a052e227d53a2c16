//! Writes one synthetic MS episode (two cameras, proprio, action, goal) for cross-language checks:
//! `cargo run -p heetr-data --example write_fixture -- OUT.mcap`. Content follows
//! `heetr_data::fixtures`: pixel(salt=4, cam, t, i), proprio = value(4, t, j), action = -value.

use heetr_data::fixtures::{camera, info, pixel, value};
use heetr_data::{CameraRole, CameraSpec, EpisodeWriter, Step};

fn main() {
    let out = std::env::args()
        .nth(1)
        .expect("usage: write_fixture OUT.mcap");
    let mut inf = info(
        "fixture",
        "door-lock-v3",
        vec![camera("corner", 84, 84)],
        8,
        4,
    );
    inf.cameras.push(CameraSpec {
        role: CameraRole::Wrist,
        ..camera("wrist", 32, 48)
    });
    let mut w = EpisodeWriter::create(&out, inf.clone()).expect("create");
    for t in 0..25 {
        let frames: Vec<Vec<u8>> = inf
            .cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| (0..cam.frame_bytes()).map(|i| pixel(4, c, t, i)).collect())
            .collect();
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let p: Vec<f32> = (0..8).map(|j| value(4, t, j)).collect();
        let a: Vec<f32> = (0..4).map(|j| -value(4, t, j)).collect();
        w.push(Step {
            images: &refs,
            proprio: Some(&p),
            action: Some(&a),
        })
        .expect("push");
    }
    let goal: Vec<u8> = (0..inf.cameras[0].frame_bytes())
        .map(|i| (i % 256) as u8)
        .collect();
    w.set_goal(0, &goal).expect("goal");
    w.finish(true, Some(20)).expect("finish");
}
