//! Identities over a clip: association alone starts a new identity at every broken 2D track;
//! tracking joins the pieces into one identity per person, across gaps where people are out of
//! every view, without ever putting two people in one identity.

mod common;

use common::*;
use posefuse::PoseFrame;
use posefuse::crf::Factors;
use posefuse::eval::identity::evaluate;
use posefuse::input::synth::{SynthConfig, generate};
use std::collections::{BTreeMap, BTreeSet};

/// Ids are numbered 0.. by first appearance.
fn numbered_by_first_frame(poses: &[PoseFrame]) -> bool {
    let mut first: BTreeMap<usize, usize> = BTreeMap::new();
    for p in poses {
        let f = first.entry(p.person).or_insert(p.frame);
        *f = (*f).min(p.frame);
    }
    let mut order: Vec<(usize, usize)> = first.iter().map(|(&id, &f)| (f, id)).collect();
    order.sort();
    order.iter().map(|x| x.1).eq(0..order.len())
}

#[test]
fn tracking_joins_broken_tracks_without_mixing_people() {
    let scene = generate(&SynthConfig { people: 3, cameras: 3, frames: 400, seed: 5, ..Default::default() });
    let gt = scene.gt.as_ref().unwrap();
    let mut cfg = config(Factors::All, 16);
    cfg.tracking.link_gap_s = 0.0;
    cfg.tracking.keep_ghosts = true;
    let raw = run_cpu(&scene, &cfg);
    cfg.tracking = Default::default();
    let tracked = run_cpu(&scene, &cfg);
    let (before, after) = (evaluate(gt, &raw.poses, None), evaluate(gt, &tracked.poses, None));
    eprintln!("identities {} -> {}; switches {} -> {}", before.identities, after.identities, before.switches, after.switches);
    assert!(before.identities > 3, "the association should break some tracks here: {}", before.identities);
    // Tracking relabels poses (and leaves out duplicates and ghosts); it never makes new ones.
    let key = |p: &PoseFrame| (p.frame, p.joints.map(|j| j.map(f32::to_bits)));
    let raw_keys: BTreeSet<_> = raw.poses.iter().map(key).collect();
    assert!(tracked.poses.iter().all(|p| raw_keys.contains(&key(p))));
    assert_eq!((after.identities, tracked.people, after.switches, after.ghost_frames), (3, 3, 0, 0));
    for a in &after.actors {
        assert_eq!((a.identities.len(), a.fragments, a.matched_frames), (1, 1, a.frames), "actor {}: {:?}", a.id, a);
    }
    assert!(numbered_by_first_frame(&tracked.poses));
}

#[test]
fn people_out_of_every_view_for_seconds_get_their_identity_back() {
    // Three people, each out of every view for 4 s, the absences overlapping (two people away
    // at once twice); seed 5 has statures 5-6 cm apart (1.57, 1.63 and 1.68 m).
    let synth = SynthConfig { people: 3, cameras: 3, frames: 600, seed: 5, away_s: 4.0, ..Default::default() };
    synth.check().unwrap();
    let scene = generate(&synth);
    let gt = scene.gt.as_ref().unwrap();
    let rec = run_cpu(&scene, &config(Factors::All, 16));
    let e = evaluate(gt, &rec.poses, None);
    for a in &e.actors {
        let away = synth.away(a.id);
        assert_eq!(a.frames, synth.frames - away.len(), "the ground truth has no pose while actor {} is away", a.id);
        assert_eq!((a.identities.len(), a.switches), (1, 0), "actor {}: {:?}", a.id, a);
        // The identity has a gap where the actor was away, and poses on both sides of it.
        let id = a.identities[0].0;
        let frames: BTreeSet<usize> = rec.poses.iter().filter(|p| p.person == id).map(|p| p.frame).collect();
        assert!(frames.iter().all(|f| !away.contains(f)));
        assert!(frames.first() < Some(&away.start) && frames.last() >= Some(&away.end));
    }
    assert_eq!((e.identities, rec.people, e.ghost_frames), (3, 3, 0));

    // Without linking across gaps, each return is a new identity.
    let mut cfg = config(Factors::All, 16);
    cfg.tracking.link_gap_s = 0.0;
    let unlinked = evaluate(gt, &run_cpu(&scene, &cfg).poses, None);
    assert!(unlinked.actors.iter().all(|a| a.identities.len() >= 2), "{:?}", unlinked.actors);
}

#[test]
fn an_absence_that_does_not_fit_the_clip_is_an_error() {
    let synth = SynthConfig { people: 3, frames: 200, away_s: 4.0, ..Default::default() };
    let err = synth.check().unwrap_err().to_string();
    assert!(err.contains("--away") && err.contains("200 frames"), "{err}");
}
