//! Identities over a long clip: association alone starts a new identity at every broken 2D
//! track; stitching joins the pieces back without ever putting two people in one identity.

mod common;

use common::*;
use posefuse::crf::Factors;
use posefuse::PoseFrame;
use posefuse::synth::{SynthConfig, generate};
use std::collections::BTreeMap;

/// Per identity: the ground-truth actor nearest to each of its poses, counted.
fn actors_per_identity(scene: &posefuse::Scene, poses: &[PoseFrame]) -> BTreeMap<usize, BTreeMap<usize, usize>> {
    let gt: BTreeMap<usize, &posefuse::scene::GtFrame> = scene.gt.as_ref().unwrap().frames.iter().map(|f| (f.frame, f)).collect();
    let mut out: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
    for p in poses {
        let g = gt[&p.frame];
        let dist = |a: &posefuse::scene::GtActor| (0..14).map(|j| (0..3).map(|k| (p.joints[j][k] as f64 - a.joints_m[j][k]).powi(2)).sum::<f64>().sqrt()).sum::<f64>();
        let nearest = g.actors.iter().min_by(|a, b| dist(a).total_cmp(&dist(b))).unwrap().id;
        *out.entry(p.person).or_default().entry(nearest).or_default() += 1;
    }
    out
}

#[test]
fn stitching_joins_broken_tracks_without_mixing_people() {
    let scene = generate(&SynthConfig { people: 3, cameras: 3, frames: 400, seed: 5, ..Default::default() });
    let mut cfg = config(Factors::All, 16);
    cfg.tracking.stitch_gap_frames = 0;
    let raw = run_cpu(&scene, &cfg);
    cfg.tracking.stitch_gap_frames = posefuse::identities::MAX_GAP_FRAMES;
    let stitched = run_cpu(&scene, &cfg);
    // The same poses, relabelled.
    let key = |p: &PoseFrame| (p.frame, p.joints.map(|j| j.map(f32::to_bits)));
    let (mut a, mut b): (Vec<_>, Vec<_>) = (raw.poses.iter().map(key).collect(), stitched.poses.iter().map(key).collect());
    a.sort();
    b.sort();
    assert_eq!(a, b);
    let purity = |poses: &[PoseFrame]| {
        let per = actors_per_identity(&scene, poses);
        let majority: usize = per.values().map(|m| m.values().max().unwrap()).sum();
        (per.len(), majority as f64 / poses.len() as f64)
    };
    let ((n_raw, p_raw), (n_st, p_st)) = (purity(&raw.poses), purity(&stitched.poses));
    eprintln!("identities {n_raw} -> {n_st}; poses with their identity's actor {p_raw:.4} -> {p_st:.4}");
    assert_eq!(stitched.people, n_st);
    assert!(n_st * 3 <= n_raw, "stitching should join most pieces: {n_raw} -> {n_st}");
    assert!(p_st >= p_raw - 0.01, "stitching mixed people: purity {p_raw} -> {p_st}");
    // Ids are numbered 0.. by first appearance.
    let mut first: BTreeMap<usize, usize> = BTreeMap::new();
    for p in &stitched.poses {
        first.entry(p.person).or_insert(p.frame);
    }
    let mut order: Vec<(usize, usize)> = first.iter().map(|(&id, &f)| (f, id)).collect();
    order.sort();
    assert_eq!(order.iter().map(|x| x.1).collect::<Vec<_>>(), (0..n_st).collect::<Vec<_>>());
}
