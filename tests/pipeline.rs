//! End-to-end properties of the CPU pipeline on synthetic scenes.

mod common;

use common::*;
use glam::DVec3;
use posefuse::model::body::*;
use posefuse::crf::{Factors, Schedule};
use posefuse::eval::evaluate;
use posefuse::input::synth::{SynthConfig, generate};

#[test]
fn all_factors_reach_95_pcp_and_beat_the_data_term() {
    let scene = generate(&SynthConfig { frames: 30, ..Default::default() });
    let gt = scene.gt.as_ref().unwrap();
    let all = run_cpu(&scene, &config(Factors::All, 64));
    let data = run_cpu(&scene, &config(Factors::Data, 64));
    let (ea, ed) = (evaluate(gt, &all.poses, None, None), evaluate(gt, &data.poses, None, None));
    assert!(ea.mean_endpoint_average >= 95.0, "PCP {}", ea.mean_endpoint_average);
    assert!(ea.mpjpe_m < ed.mpjpe_m * 0.9, "BP MPJPE {} vs data only {}", ea.mpjpe_m, ed.mpjpe_m);
    assert_eq!(ea.actors.len(), 3);
}

/// Move joint `j` at `from` at `frame` in every camera's heat map and 2D detections, as a
/// detector that got it wrong would: erase its peak and draw one of height `peak` where `to`
/// projects, the detected keypoint moved there too (removed where `peak` is 0).
fn move_peak(scene: &mut posefuse::Scene, frame: usize, j: usize, from: DVec3, to: DVec3, peak: f32) {
    let cameras = 0..scene.cameras.len();
    move_peak_in(scene, cameras, frame, j, from, to, peak)
}

/// `move_peak` in `cameras` only.
fn move_peak_in(scene: &mut posefuse::Scene, cameras: std::ops::Range<usize>, frame: usize, j: usize, from: DVec3, to: DVec3, peak: f32) {
    for c in cameras {
        let cam = scene.cameras[c].clone();
        let Some(p) = cam.project(from) else { continue };
        let q = cam.project(to);
        for d in scene.detections[c][frame].iter_mut() {
            let k = d.joints[j];
            if k[2] > 0.0 && (k[0] as f64 - p.x).hypot(k[1] as f64 - p.y) < 25.0 {
                d.joints[j] = match q {
                    Some(q) if peak > 0.0 => [q.x as f32, q.y as f32, peak],
                    _ => [0.0; 3],
                };
            }
        }
        let l = scene.layouts[c];
        let map = scene.maps_mut().unwrap().map_mut(frame, c, j);
        for y in 0..l.height {
            for x in 0..l.width {
                let (u, v) = ((x as f64 + 0.5) * l.scale as f64, (y as f64 + 0.5) * l.scale as f64);
                if (u - p.x).hypot(v - p.y) < 25.0 {
                    map[(y * l.width + x) as usize] = 0.0;
                }
            }
        }
        if let Some(q) = cam.project(to) {
            scene.maps_mut().unwrap().splat(frame, c, j, [q.x as f32, q.y as f32], peak, 6.0);
        }
    }
}

#[test]
fn temporal_term_repairs_a_joint_wrong_in_one_frame() {
    let mut scene = small_scene(24, 3);
    let (frame, j) = (12, R_WRIST);
    let truth = DVec3::from(scene.gt.as_ref().unwrap().frames[frame].actors[0].joints_m[j]);
    let wrong = truth + DVec3::new(0.0, 0.0, 0.35);
    move_peak(&mut scene, frame, j, truth, wrong, 0.9);
    // Keep a weak trace of the true position (the detector is unsure, not blind).
    for c in 0..scene.cameras.len() {
        if let Some(p) = scene.cameras[c].project(truth) {
            scene.maps_mut().unwrap().splat(frame, c, j, [p.x as f32, p.y as f32], 0.25, 6.0);
        }
    }
    let data = run_cpu(&scene, &config(Factors::Data, 64));
    let temp = run_cpu(&scene, &config(Factors::Temporal, 64));
    let (pd, _) = matched(&scene, &data.poses, 0, frame);
    let (pt, _) = matched(&scene, &temp.poses, 0, frame);
    assert!((pd[j] - truth).length() > 0.2, "data term alone should follow the wrong peak: {}", (pd[j] - truth).length());
    // Back within the scene's ordinary error (median about 4 cm with this detector noise).
    assert!((pt[j] - truth).length() < 0.10, "temporal term should repair it: {}", (pt[j] - truth).length());
}

#[test]
fn collision_term_separates_a_left_right_pair() {
    let mut scene = small_scene(16, 4);
    let gt = scene.gt.clone().unwrap();
    // A frame where the ankles are well apart.
    let frame = (0..16).max_by(|&a, &b| {
        let d = |f: usize| (DVec3::from(gt.frames[f].actors[0].joints_m[R_ANKLE]) - DVec3::from(gt.frames[f].actors[0].joints_m[L_ANKLE])).length();
        d(a).total_cmp(&d(b))
    }).unwrap();
    let (r, l) = (DVec3::from(gt.frames[frame].actors[0].joints_m[R_ANKLE]), DVec3::from(gt.frames[frame].actors[0].joints_m[L_ANKLE]));
    assert!((r - l).length() > 0.2);
    // The left-ankle map peaks on the right ankle, with a slightly weaker peak where the left
    // ankle is (a left/right confusion of the detector).
    move_peak(&mut scene, frame, L_ANKLE, l, r, 0.9);
    for c in 0..scene.cameras.len() {
        if let Some(p) = scene.cameras[c].project(l) {
            scene.maps_mut().unwrap().splat(frame, c, L_ANKLE, [p.x as f32, p.y as f32], 0.75, 6.0);
        }
    }
    let data = run_cpu(&scene, &config(Factors::Data, 64));
    let col = run_cpu(&scene, &config(Factors::Collision, 64));
    let (pd, _) = matched(&scene, &data.poses, 0, frame);
    let (pc, _) = matched(&scene, &col.poses, 0, frame);
    println!("data: l-r {:.3}, l-truth {:.3}; collision: l-r {:.3} l-truth {:.3}", (pd[L_ANKLE] - pd[R_ANKLE]).length(), (pd[L_ANKLE] - l).length(), (pc[L_ANKLE] - pc[R_ANKLE]).length(), (pc[L_ANKLE] - l).length());
    assert!((pd[L_ANKLE] - pd[R_ANKLE]).length() < 0.10, "data term should put both ankles on one peak");
    assert!((pc[L_ANKLE] - l).length() < 0.06, "collision term should move the left ankle back: {}", (pc[L_ANKLE] - l).length());
}

/// Beliefs change by < 1e-4 between iterations 4 and 5, for both schedules with the defaults
/// (temporal chains solved exactly in blocks, the two sides of the body in turn), on two
/// scenes. (Loopy BP on the ternary factors themselves moved beliefs by 0.054 there:
/// docs/DESIGN.md.) One BP run per case, its beliefs read after every iteration.
#[test]
fn both_schedules_converge_in_five_iterations() {
    use posefuse::bp::engine::{Engine, Problem};
    for (frames, seed) in [(20, 5), (40, 8)] {
        let scene = small_scene(frames, seed);
        let mut cfg = config(Factors::All, 32);
        let pfs = posefuse::associate::associate(&scene, &cfg.association);
        let pos = posefuse::hypotheses::generate(&scene, &pfs, &cfg.hypotheses).unwrap();
        let graph = posefuse::crf::Graph::build(&pfs, scene.frames, 32, Factors::All);
        let cams: Vec<_> = scene.cameras.iter().map(|c| c.gpu()).collect();
        let inputs = posefuse::pipeline::engine_inputs(&scene, &pfs, &posefuse::evidence::joint_views(&scene, &pfs)).unwrap();
        for schedule in [Schedule::Sweep, Schedule::Parallel] {
            cfg.crf.schedule = schedule;
            let mut e = posefuse::bp::cpu::CpuEngine::new();
            e.prepare(&Problem { graph: &graph, positions: &pos, cameras: &cams, maps: &inputs.maps, pf_frames: &inputs.pf_frames, joint_cams: &inputs.joint_cams, params: &cfg.crf }).unwrap();
            posefuse::bp::schedule::data_term(&mut e, &graph, &posefuse::bp::schedule::chunks(scene.frames, 7), |f0, n| scene.heat_chunk(f0, n)).unwrap();
            let mut after: Vec<Vec<f32>> = Vec::new();
            posefuse::bp::schedule::belief_propagation_with(&mut e, &graph, &cfg.crf, &mut |_, e| {
                after.push(e.read_beliefs()?);
                Ok(())
            })
            .unwrap();
            assert_eq!(after.len(), 5);
            let change = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(a, b)| (a.exp() - b.exp()).abs()).fold(0.0f32, f32::max);
            let (first, last) = (change(&after[0], &after[1]), change(&after[3], &after[4]));
            eprintln!("{frames} frames, {schedule:?}: belief change 1->2 {first}, 4->5 {last}");
            assert!(first > 1e-2, "{schedule:?}: BP should have work to do (1->2 change {first})");
            assert!(last < 1e-4, "{frames} frames, {schedule:?}: beliefs still change by {last} between iterations 4 and 5");
        }
    }
}

#[test]
fn same_seed_gives_identical_bytes_whatever_the_thread_count() {
    let scene = small_scene(14, 6);
    let cfg = config(Factors::All, 32);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| posefuse::output::poses_json::to_string(&run_cpu(&scene, &cfg).poses, &cfg))
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
    let mut other = cfg.clone();
    other.hypotheses.seed = 99;
    assert_ne!(one, posefuse::output::poses_json::to_string(&run_cpu(&scene, &other).poses, &other));
}

#[test]
fn sweep_and_parallel_both_reconstruct_well() {
    let scene = small_scene(20, 7);
    for schedule in [Schedule::Sweep, Schedule::Parallel] {
        let mut cfg = config(Factors::All, 32);
        cfg.crf.schedule = schedule;
        let e = evaluate(scene.gt.as_ref().unwrap(), &run_cpu(&scene, &cfg).poses, None, None);
        assert!(e.mean_endpoint_average >= 95.0, "{schedule:?}: {}", e.mean_endpoint_average);
    }
}

/// Windows: a clip at most a window long is one window (the single-window run); longer clips
/// are cut into windows of `window` frames that cover it, each starting `overlap` frames before
/// the previous ends; short windows stay within a point of PCP of the whole clip on the
/// synthetic scene, write every person-frame once and keep identities.
#[test]
fn windowed_reconstruction_matches_the_whole_clip() {
    let scene = small_scene(60, 13);
    let gt = scene.gt.as_ref().unwrap();
    let mut cfg = config(Factors::All, 32);
    for (window, frames) in [(0, 60), (60, 60), (64, 60)] {
        cfg.window = window;
        assert_eq!(posefuse::pipeline::windows(&cfg, frames), [(0, frames)], "window {window}, {frames} frames");
    }
    for (window, frames) in [(16, 17), (24, 60), (59, 60), (300, 1000)] {
        cfg.window = window;
        let spans = posefuse::pipeline::windows(&cfg, frames);
        assert!(spans.len() >= 2, "window {window}, {frames} frames: {spans:?}");
        assert_eq!((spans[0].0, spans.last().unwrap().1), (0, frames), "{spans:?} covers the clip");
        for w in spans.windows(2) {
            assert_eq!(w[0].1 - w[1].0, cfg.overlap(), "{spans:?}: consecutive windows share the overlap");
            assert!(w[0].1 - w[0].0 == window && w[1].1 <= frames, "{spans:?}");
        }
    }
    cfg.window = 0;
    let whole = run_cpu(&scene, &cfg);
    cfg.window = 24;
    assert_eq!(posefuse::pipeline::windows(&cfg, scene.frames).len(), 3, "the windowed run takes the windows' path");
    let windowed = run_cpu(&scene, &cfg);
    let frames_of = |poses: &[posefuse::PoseFrame]| poses.iter().map(|p| p.frame).collect::<std::collections::BTreeSet<_>>();
    assert_eq!(frames_of(&windowed.poses), frames_of(&whole.poses), "the same frames");
    assert_eq!(windowed.poses.len(), whole.poses.len(), "every person-frame once");
    let (a, b) = (evaluate(gt, &whole.poses, None, None), evaluate(gt, &windowed.poses, None, None));
    assert!((a.mean_endpoint_average - b.mean_endpoint_average).abs() <= 1.0, "whole {} vs windowed {}", a.mean_endpoint_average, b.mean_endpoint_average);
    assert!(windowed.people <= whole.people + 1, "identities carried across windows: {} vs {}", windowed.people, whole.people);
    eprintln!("PCP whole {:.2}, windows of 24: {:.2}; people {} vs {}", a.mean_endpoint_average, b.mean_endpoint_average, whole.people, windowed.people);
}

/// `posefuse bench`'s per-kernel timer changes no result, and what it counts is the schedule's
/// shape: per iteration the two sides' chains, collision and limb rounds after each, beliefs
/// after each call.
#[test]
fn stage_timer_changes_nothing_and_sees_the_schedule() {
    let scene = small_scene(10, 3);
    let cfg = config(Factors::All, 16);
    let plain = run_cpu(&scene, &cfg);
    let mut cpu = posefuse::bp::cpu::CpuEngine::new();
    let mut timer = posefuse::bp::stage_timer::StageTimer::new(&mut cpu);
    let timed = posefuse::reconstruct(&scene, &cfg, &mut timer).unwrap();
    assert_eq!(plain.poses, timed.poses);
    let calls = |stage: &str| timer.stages.iter().find(|s| s.0 == stage).map_or(0, |s| s.2);
    let (it, rounds) = (cfg.crf.iterations, cfg.crf.limb_rounds);
    assert_eq!((calls("chain"), calls("collision"), calls("limb")), (2 * it, 2 * it, 2 * it * rounds));
    assert_eq!(calls("beliefs"), 1 + (4 + 2 * rounds) * it);
    // The bones' lengths from the data term, then after each iteration but the last.
    assert_eq!((calls("temporal"), calls("argmax"), calls("lengths")), (0, 1, it));
    // Every engine call happens inside the data term, BP and argmax stages: the timed calls
    // together take no longer than those stages.
    let kernels: f64 = timer.stages.iter().map(|s| s.1).sum();
    let stages: f64 = timed.timings.iter().filter(|t| matches!(t.0, "data_term" | "bp" | "argmax")).map(|t| t.1).sum();
    assert!(kernels > 0.0 && kernels <= stages, "engine calls {kernels} s, their stages {stages} s");
}

/// A joint no camera sees (a wrist hidden in every view for five frames) gets its position
/// from the skeleton and temporal terms, its forearm keeps its length, and its confidence is 0.
#[test]
fn a_joint_no_camera_sees_keeps_its_bone_and_says_so() {
    let mut scene = small_scene(24, 3);
    let gt = scene.gt.clone().unwrap();
    let hidden = 10..15;
    for frame in hidden.clone() {
        let truth = DVec3::from(gt.frames[frame].actors[0].joints_m[L_WRIST]);
        move_peak(&mut scene, frame, L_WRIST, truth, truth, 0.0);
    }
    let rec = run_cpu(&scene, &config(Factors::All, 64));
    for frame in hidden {
        let g = gt.frames[frame].actors[0].joints_m.map(DVec3::from);
        let (p, _) = matched(&scene, &rec.poses, 0, frame);
        let pose = rec.poses.iter().find(|q| q.frame == frame && (DVec3::new(q.joints[0][0] as f64, q.joints[0][1] as f64, q.joints[0][2] as f64) - p[0]).length() < 1e-6).unwrap();
        let forearm = (p[L_WRIST] - p[L_ELBOW]).length();
        let truth = (g[L_WRIST] - g[L_ELBOW]).length();
        eprintln!("frame {frame}: wrist {:.3} m off, forearm {forearm:.3} m (truth {truth:.3}), confidence {}", (p[L_WRIST] - g[L_WRIST]).length(), pose.joints[L_WRIST][3]);
        assert_eq!(pose.joints[L_WRIST][3], 0.0, "frame {frame}: a joint no camera saw");
        assert!((forearm - truth).abs() < 0.06, "frame {frame}: forearm {forearm:.3} m, truth {truth:.3}");
        assert!((p[L_WRIST] - g[L_WRIST]).length() < 0.2, "frame {frame}: wrist {:.3} m off", (p[L_WRIST] - g[L_WRIST]).length());
        assert!(pose.joints[L_ELBOW][3] > 0.0);
    }
}

/// The skeleton's check on the evidence (`evidence::check_bones`): a knee that only two views
/// hold, one of them on another point (a neighbour's knee), so that the two triangulate a thigh
/// outside the band, loses both views and is predicted at the thigh's length from its hip; the
/// same knee where its two views agree, and every other joint, keep their views.
#[test]
fn a_knee_two_views_disagree_on_is_left_to_the_priors() {
    use posefuse::evidence::{BONE_BAND_HI, BONE_BAND_LO, JointViews, check_bones, joint_views};
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let at = |v: &JointViews, i: usize, j: usize| v.points[i * NUM_JOINTS + j].unwrap();
    // Person-frames whose left knee four views saw: two of them lose it; in `wrong`, one of the
    // two left is moved.
    let four: Vec<usize> = (0..pfs.len()).filter(|&i| before.count(i * NUM_JOINTS + L_KNEE) == 4).collect();
    assert!(four.len() >= 10, "{} person-frames with a knee in four views", four.len());
    let (wrong, right) = (four[0], four[1]);
    for &i in &[wrong, right] {
        for &(c, k) in &pfs[i].views[..2] {
            scene.detections[c][pfs[i].frame][k].joints[L_KNEE][2] = 0.0;
        }
    }
    // The moved view: its keypoint where a point 0.8 m off the knee projects, in the first
    // direction that makes the thigh's triangulation leave the band.
    let (c, k) = pfs[wrong].views[2];
    let (knee, hip) = (at(&before, wrong, L_KNEE), at(&before, wrong, L_HIP));
    let original = scene.detections[c][pfs[wrong].frame][k].joints[L_KNEE];
    let moved = [DVec3::X, DVec3::NEG_X, DVec3::Y, DVec3::NEG_Y, DVec3::Z, DVec3::NEG_Z].into_iter().find(|&dir| {
        let p = scene.cameras[c].project(knee + dir * 0.8).unwrap();
        scene.detections[c][pfs[wrong].frame][k].joints[L_KNEE] = [p.x as f32, p.y as f32, original[2]];
        let r = (at(&joint_views(&scene, &pfs), wrong, L_KNEE) - hip).length() / (knee - hip).length();
        !(BONE_BAND_LO..=BONE_BAND_HI).contains(&r)
    });
    assert!(moved.is_some(), "no direction moves the thigh out of the band");
    let mut views = joint_views(&scene, &pfs);
    let two = |v: &JointViews| (v.count(wrong * NUM_JOINTS + L_KNEE), v.count(right * NUM_JOINTS + L_KNEE));
    assert_eq!(two(&views), (2, 2));
    let unchecked = views.cameras.clone();
    assert_eq!(check_bones(&scene, &pfs, &mut views), 1);
    assert_eq!(two(&views), (0, 2));
    assert!((0..unchecked.len()).filter(|&v| v != wrong * NUM_JOINTS + L_KNEE).all(|v| views.cameras[v] == unchecked[v]), "only the wrong knee's views are cleared");
    // Predicted from its hip at the person's thigh length, near where it is.
    let predicted = posefuse::hypotheses::predict(&scene, &pfs, &views)[wrong * NUM_JOINTS + L_KNEE].expect("the cleared knee is predicted");
    let (parent, thigh) = predicted.bone.unwrap();
    assert_eq!(parent, hip);
    assert!(((predicted.centre - hip).length() - thigh).abs() < 1e-9);
    assert!((thigh - (knee - hip).length()).abs() < 0.03, "thigh {thigh} vs {} in this frame", (knee - hip).length());
    assert!((predicted.centre - knee).length() < 0.1, "predicted {} m from the knee", (predicted.centre - knee).length());
}

/// Two weak views that disagree (`evidence::check_weak_pairs`): a wrist whose two views both
/// score below `WEAK_SCORE` and whose rays pass 15 cm apart loses them; the same with one view
/// sure of it, or with two weak views that meet, keeps them, and so does every other joint.
#[test]
fn a_joint_two_weak_views_disagree_on_is_left_to_the_priors() {
    use posefuse::evidence::{JointViews, WEAK_SCORE, check_weak_pairs, joint_views};
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let ray_of = |scene: &posefuse::Scene, i: usize, n: usize| view_ray(scene, &pfs[i], n, L_WRIST);
    let meets = |i: usize| posefuse::model::camera::ray_distance(&ray_of(&scene, i, 2), &ray_of(&scene, i, 3)) < 0.02;
    let four: Vec<usize> = (0..pfs.len()).filter(|&i| before.count(i * NUM_JOINTS + L_WRIST) == 4 && meets(i)).collect();
    assert!(four.len() >= 3, "{} person-frames with a wrist in four views, two of them meeting", four.len());
    let (weak_apart, sure_apart, weak_meeting) = (four[0], four[1], four[2]);
    let weak = WEAK_SCORE - 0.05;
    for i in [weak_apart, sure_apart, weak_meeting] {
        for n in 0..4 {
            let (c, k) = pfs[i].views[n];
            let score = match n {
                0 | 1 => 0.0,
                3 if i == sure_apart => 0.9,
                _ => weak,
            };
            scene.detections[c][pfs[i].frame][k].joints[L_WRIST][2] = score;
        }
    }
    // View 3's keypoint moved to where a point 15 cm across its line of sight projects.
    for i in [weak_apart, sure_apart] {
        let (c, k) = pfs[i].views[3];
        let wrist = before.points[i * NUM_JOINTS + L_WRIST].unwrap();
        let sight = (wrist - ray_of(&scene, i, 3).origin).normalize();
        let q = scene.cameras[c].project(wrist + DVec3::Z.reject_from(sight).normalize() * 0.15).unwrap();
        let kp = &mut scene.detections[c][pfs[i].frame][k].joints[L_WRIST];
        (kp[0], kp[1]) = (q.x as f32, q.y as f32);
        let apart = posefuse::model::camera::ray_distance(&ray_of(&scene, i, 2), &ray_of(&scene, i, 3));
        assert!(apart > 0.1, "the moved view's ray passes {apart:.3} m from the other's");
    }

    let mut views = joint_views(&scene, &pfs);
    let count = |v: &JointViews, i: usize| v.count(i * NUM_JOINTS + L_WRIST);
    assert_eq!([count(&views, weak_apart), count(&views, sure_apart), count(&views, weak_meeting)], [2, 2, 2]);
    let unchecked = views.cameras.clone();
    assert_eq!(check_weak_pairs(&scene, &pfs, &mut views), 1);
    assert_eq!([count(&views, weak_apart), count(&views, sure_apart), count(&views, weak_meeting)], [0, 2, 2]);
    assert!(views.points[weak_apart * NUM_JOINTS + L_WRIST].is_none());
    let moved = weak_apart * NUM_JOINTS + L_WRIST;
    assert!((0..unchecked.len()).filter(|&v| v != moved).all(|v| views.cameras[v] == unchecked[v]), "only the weak, disagreeing wrist's views are cleared");
}

/// A hidden ankle beyond a knee one view saw (`hypotheses::predict`): its hypotheses stand on
/// the shank's sphere about the point of the knee's ray nearest the knee's prediction, not
/// about the prediction itself, which the knee's own view cannot reach.
#[test]
fn a_hidden_ankle_follows_the_ray_of_a_knee_one_view_saw() {
    use posefuse::evidence::joint_views;
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let i = (0..pfs.len()).find(|&i| pfs[i].frame == 10 && [L_KNEE, L_ANKLE].iter().all(|&j| before.count(i * NUM_JOINTS + j) == 4)).expect("a person-frame with a leg in four views");
    let kept = nearest_view(&scene, &pfs[i], &before, i, L_KNEE);
    for (n, &(c, k)) in pfs[i].views.iter().enumerate() {
        let joints = &mut scene.detections[c][pfs[i].frame][k].joints;
        joints[L_ANKLE][2] = 0.0;
        if n != kept {
            joints[L_KNEE][2] = 0.0;
        }
    }
    let views = joint_views(&scene, &pfs);
    assert_eq!((views.count(i * NUM_JOINTS + L_KNEE), views.count(i * NUM_JOINTS + L_ANKLE)), (1, 0));
    let predicted = posefuse::hypotheses::predict(&scene, &pfs, &views);
    let knee = predicted[i * NUM_JOINTS + L_KNEE].expect("the one-view knee is predicted");
    let ankle = predicted[i * NUM_JOINTS + L_ANKLE].expect("the hidden ankle is predicted");
    let ray = view_ray(&scene, &pfs[i], kept, L_KNEE);
    let off_ray = |p: DVec3| ray.distance_to(p);
    assert!(off_ray(knee.centre) > 0.001, "the knee's prediction is {:.4} m off its ray: nothing to show", off_ray(knee.centre));
    let (base, shank) = ankle.bone.expect("the ankle's bone to the knee");
    assert!(off_ray(base) < 1e-9, "the ankle's sphere stands {:.4} m off the knee's ray", off_ray(base));
    assert!((base - knee.centre).dot(ray.dir).abs() < 1e-9, "the point of the ray nearest the knee's prediction");
    assert!(((ankle.centre - base).length() - shank).abs() < 1e-9);
}

/// The view (index into `pf.views`) whose ray of joint `j` passes nearest where the views
/// triangulated it (`views`, person-frame `i`).
fn nearest_view(scene: &posefuse::Scene, pf: &posefuse::associate::PersonFrame, views: &posefuse::evidence::JointViews, i: usize, j: usize) -> usize {
    let at = views.points[i * NUM_JOINTS + j].unwrap();
    let distance = |n: usize| view_ray(scene, pf, n, j).distance_to(at);
    (0..pf.views.len()).min_by(|&a, &b| distance(a).total_cmp(&distance(b))).unwrap()
}

/// The ray of joint `j`'s keypoint in view `n` (index into `pf.views`).
fn view_ray(scene: &posefuse::Scene, pf: &posefuse::associate::PersonFrame, n: usize, j: usize) -> posefuse::model::camera::Ray {
    let (c, k) = pf.views[n];
    let kp = scene.detections[c][pf.frame][k].joints[j];
    scene.cameras[c].ray(glam::DVec2::new(kp[0] as f64, kp[1] as f64))
}

/// The limbs' reach on the evidence (`evidence::check_reach`): a wrist that its two views agree
/// on (both on a neighbour's hand) but that lies 1.5 times the arm's length from the shoulder,
/// and a wrist one view saw whose ray passes that far from the shoulder, lose their views; the
/// same wrist where it is, and every other joint, keep theirs. `check_bones` lets both through
/// when the elbow is not triangulated.
#[test]
fn a_hand_out_of_its_arms_reach_is_left_to_the_priors() {
    use posefuse::evidence::{JointViews, REACH_MARGIN, check_bones, check_reach, joint_views};
    use posefuse::model::skeleton::{BONES, NUM_BONES};
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let four: Vec<usize> = (0..pfs.len()).filter(|&i| before.count(i * NUM_JOINTS + L_WRIST) == 4 && before.count(i * NUM_JOINTS + L_ELBOW) == 4).collect();
    assert!(four.len() >= 10, "{} person-frames with a wrist and elbow in four views", four.len());
    let (two_far, one_far, right) = (four[0], four[1], four[2]);
    let lengths = before.bone_lengths(&pfs);
    let arm = |i: usize| {
        let len = &lengths[pfs[i].person * NUM_BONES..];
        let bone = |name: &str| len[BONES.iter().position(|b| b.name == name).unwrap()] as f64;
        bone("upper_arm_l") + bone("forearm_l")
    };
    // Each elbow left to one view (the one whose ray passes nearest the elbow: a synthetic
    // view can hold a swapped or noisy elbow, which `check_reach` would rightly clear), each
    // wrist to two (`one_far`: one).
    for &i in &[two_far, one_far, right] {
        let det = |n: usize| pfs[i].views[n];
        let kept = nearest_view(&scene, &pfs[i], &before, i, L_ELBOW);
        for n in (0..4).filter(|&n| n != kept) {
            let (c, k) = det(n);
            scene.detections[c][pfs[i].frame][k].joints[L_ELBOW][2] = 0.0;
        }
        for n in 0..if i == one_far { 3 } else { 2 } {
            let (c, k) = det(n);
            scene.detections[c][pfs[i].frame][k].joints[L_WRIST][2] = 0.0;
        }
    }
    let at = |v: &JointViews, i: usize, j: usize| v.points[i * NUM_JOINTS + j].unwrap();
    let shoulder = |i: usize| at(&before, i, L_SHOULDER);
    let far = |i: usize| {
        let s = shoulder(i);
        s + (at(&before, i, L_WRIST) - s).normalize() * 1.5 * REACH_MARGIN * arm(i)
    };
    let mut project = |i: usize, n: usize, p: DVec3| {
        let (c, k) = pfs[i].views[n];
        let q = scene.cameras[c].project(p).unwrap();
        let kp = &mut scene.detections[c][pfs[i].frame][k].joints[L_WRIST];
        (kp[0], kp[1]) = (q.x as f32, q.y as f32);
        scene.cameras[c].ray(glam::DVec2::new(q.x, q.y))
    };
    let (p, q) = (far(two_far), far(one_far));
    project(two_far, 2, p);
    project(two_far, 3, p);
    let ray = project(one_far, 3, q);
    let ray_distance = ray.distance_to(shoulder(one_far));
    assert!(ray_distance > REACH_MARGIN * arm(one_far), "the moved view's ray passes {ray_distance:.2} m from the shoulder");

    let mut views = joint_views(&scene, &pfs);
    let wrist = |v: &JointViews, i: usize| v.count(i * NUM_JOINTS + L_WRIST);
    assert_eq!([wrist(&views, two_far), wrist(&views, one_far), wrist(&views, right)], [2, 1, 2]);
    assert!((at(&views, two_far, L_WRIST) - p).length() < 0.01, "the two moved views meet at the far point");
    assert_eq!(check_bones(&scene, &pfs, &mut views), 0, "the bone check cannot see these wrists");
    let unchecked = views.cameras.clone();
    assert_eq!(check_reach(&scene, &pfs, &mut views), 2);
    assert_eq!([wrist(&views, two_far), wrist(&views, one_far), wrist(&views, right)], [0, 0, 2]);
    let moved = [two_far * NUM_JOINTS + L_WRIST, one_far * NUM_JOINTS + L_WRIST];
    assert!((0..unchecked.len()).filter(|v| !moved.contains(v)).all(|v| views.cameras[v] == unchecked[v]), "only the moved wrists' views are cleared");
}

/// The limbs' reach on a joint one view saw (`evidence::check_reach`): an elbow whose one view's
/// ray passes 1.5 times the margin times the upper arm from the triangulated shoulder, and a
/// wrist whose one view's ray passes that far (in forearms) from the triangulated elbow but
/// within the arm's reach of the shoulder, lose their view; an elbow one view saw where it is
/// keeps it, and so does every other joint. Neither moved joint is triangulated, so the bone
/// check cannot see them, and the wrist's ray is not out of the two bones' reach.
#[test]
fn a_joint_one_view_saw_off_its_bone_is_left_to_the_priors() {
    use posefuse::evidence::{JointViews, REACH_MARGIN, check_bones, check_reach, joint_views};
    use posefuse::model::skeleton::{BONES, NUM_BONES};
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let four: Vec<usize> = (0..pfs.len()).filter(|&i| [L_SHOULDER, L_ELBOW, L_WRIST].iter().all(|&j| before.count(i * NUM_JOINTS + j) == 4)).collect();
    assert!(four.len() >= 10, "{} person-frames with a left arm in four views", four.len());
    let (off_arm, off_forearm, in_place) = (four[0], four[1], four[2]);
    let lengths = before.bone_lengths(&pfs);
    let bone = |i: usize, name: &str| lengths[pfs[i].person * NUM_BONES + BONES.iter().position(|b| b.name == name).unwrap()] as f64;
    let at = |i: usize, j: usize| before.points[i * NUM_JOINTS + j].unwrap();
    // Each moved joint left to its last view, the elbow in place to its most accurate one: the
    // others' scores zeroed.
    for (i, j) in [(off_arm, L_ELBOW), (off_forearm, L_WRIST), (in_place, L_ELBOW)] {
        let kept = if i == in_place { nearest_view(&scene, &pfs[i], &before, i, j) } else { 3 };
        for n in (0..4).filter(|&n| n != kept) {
            let (c, k) = pfs[i].views[n];
            scene.detections[c][pfs[i].frame][k].joints[j][2] = 0.0;
        }
    }
    // The last view's keypoint moved to `from + d` with d across that view's line of sight
    // (towards `towards`), `distance` long; returns the moved ray's distance from `from`.
    let mut move_across = |i: usize, j: usize, from: DVec3, towards: DVec3, distance: f64| {
        let (c, k) = pfs[i].views[3];
        let sight = (from - scene.cameras[c].ray(scene.cameras[c].project(from).unwrap()).origin).normalize();
        let across = (towards - from).reject_from(sight).normalize();
        let q = scene.cameras[c].project(from + across * distance).unwrap();
        let kp = &mut scene.detections[c][pfs[i].frame][k].joints[j];
        (kp[0], kp[1]) = (q.x as f32, q.y as f32);
        let ray = scene.cameras[c].ray(q);
        ray.distance_to(from)
    };
    let upper_arm = bone(off_arm, "upper_arm_l");
    let d = move_across(off_arm, L_ELBOW, at(off_arm, L_SHOULDER), at(off_arm, L_ELBOW), 1.5 * REACH_MARGIN * upper_arm);
    assert!(d > REACH_MARGIN * upper_arm, "the elbow's ray passes {d:.2} m from the shoulder (upper arm {upper_arm:.2} m)");
    let forearm = bone(off_forearm, "forearm_l");
    let d = move_across(off_forearm, L_WRIST, at(off_forearm, L_ELBOW), at(off_forearm, L_SHOULDER), 1.5 * REACH_MARGIN * forearm);
    assert!(d > REACH_MARGIN * forearm, "the wrist's ray passes {d:.2} m from the elbow (forearm {forearm:.2} m)");
    let shoulder = at(off_forearm, L_SHOULDER);
    let ray = view_ray(&scene, &pfs[off_forearm], 3, L_WRIST);
    let reach = REACH_MARGIN * (bone(off_forearm, "upper_arm_l") + forearm);
    assert!(ray.distance_to(shoulder) < reach, "the wrist's ray is within the arm's reach of the shoulder");

    let mut views = joint_views(&scene, &pfs);
    let count = |v: &JointViews, i: usize, j: usize| v.count(i * NUM_JOINTS + j);
    assert_eq!([count(&views, off_arm, L_ELBOW), count(&views, off_forearm, L_WRIST), count(&views, in_place, L_ELBOW)], [1, 1, 1]);
    assert_eq!(check_bones(&scene, &pfs, &mut views), 0, "the bone check cannot see joints one view saw");
    let unchecked = views.cameras.clone();
    assert_eq!(check_reach(&scene, &pfs, &mut views), 2);
    assert_eq!([count(&views, off_arm, L_ELBOW), count(&views, off_forearm, L_WRIST), count(&views, in_place, L_ELBOW)], [0, 0, 1]);
    let moved = [off_arm * NUM_JOINTS + L_ELBOW, off_forearm * NUM_JOINTS + L_WRIST];
    assert!((0..unchecked.len()).filter(|v| !moved.contains(v)).all(|v| views.cameras[v] == unchecked[v]), "only the moved joints' views are cleared");
}

/// The floor's check (`evidence::check_floor`): an ankle whose two views agree on a point 0.3 m
/// below it (under the floor) loses its views; one moved 0.05 m down, and every other joint,
/// keep theirs.
#[test]
fn an_ankle_below_the_floor_is_left_to_the_priors() {
    use posefuse::evidence::{FLOOR_MARGIN_M, JointViews, check_floor, joint_views};
    let mut scene = generate(&SynthConfig { frames: 20, ..Default::default() });
    let pfs = posefuse::associate::associate(&scene, &Default::default());
    let before = joint_views(&scene, &pfs);
    let four: Vec<usize> = (0..pfs.len()).filter(|&i| before.count(i * NUM_JOINTS + L_ANKLE) == 4).collect();
    assert!(four.len() >= 10, "{} person-frames with an ankle in four views", four.len());
    // The synthetic world is z-up, its ankles near the floor.
    let up = DVec3::Z;
    let mut heights: Vec<f64> = four.iter().map(|&i| before.points[i * NUM_JOINTS + L_ANKLE].unwrap().dot(up)).collect();
    heights.sort_by(f64::total_cmp);
    assert!(heights[heights.len() / 2] < 0.2, "ankles' median height {:.2} m", heights[heights.len() / 2]);
    let (deep, shallow) = (four[0], four[1]);
    for (i, drop) in [(deep, 0.3), (shallow, 0.05)] {
        let ankle = before.points[i * NUM_JOINTS + L_ANKLE].unwrap();
        for n in 0..4 {
            let (c, k) = pfs[i].views[n];
            let kp = &mut scene.detections[c][pfs[i].frame][k].joints[L_ANKLE];
            if n < 2 {
                kp[2] = 0.0;
            } else {
                let q = scene.cameras[c].project(ankle - up * drop).unwrap();
                (kp[0], kp[1]) = (q.x as f32, q.y as f32);
            }
        }
    }
    assert!(0.3 > FLOOR_MARGIN_M + (heights[heights.len() - 1] - heights[0]), "0.3 m down is below the floor's margin");
    let mut views = joint_views(&scene, &pfs);
    let ankle = |v: &JointViews, i: usize| v.count(i * NUM_JOINTS + L_ANKLE);
    assert_eq!([ankle(&views, deep), ankle(&views, shallow)], [2, 2]);
    let unchecked = views.cameras.clone();
    assert_eq!(check_floor(&pfs, &mut views, up), 1);
    assert_eq!([ankle(&views, deep), ankle(&views, shallow)], [0, 2]);
    assert!((0..unchecked.len()).filter(|&v| v != deep * NUM_JOINTS + L_ANKLE).all(|v| views.cameras[v] == unchecked[v]), "only the sunk ankle's views are cleared");
    // Without ankles three views placed there is no floor to go by: nothing is cleared.
    let mut two_views = joint_views(&scene, &pfs);
    for v in (0..two_views.cameras.len()).filter(|v| matches!(v % NUM_JOINTS, L_ANKLE | R_ANKLE)) {
        while two_views.count(v) > 2 {
            two_views.cameras[v] &= two_views.cameras[v] - 1;
        }
    }
    assert_eq!(check_floor(&pfs, &mut two_views, up), 0);
}

/// `--up` given is the up the CRF's shin factors use (not only the exports'): on a z-up scene
/// with a right ankle one camera sees for eight frames, "+z" gives the same poses as detecting
/// it, and "-z" (wrong) lifts that ankle along its one ray.
#[test]
fn the_given_up_is_the_one_the_shins_rise_towards() {
    use posefuse::output::up::UpChoice;
    let mut scene = small_scene(24, 3);
    let gt = scene.gt.clone().unwrap();
    let (hidden, cameras) = (8..16, 1..scene.cameras.len());
    for frame in hidden.clone() {
        let truth = DVec3::from(gt.frames[frame].actors[0].joints_m[R_ANKLE]);
        move_peak_in(&mut scene, cameras.clone(), frame, R_ANKLE, truth, truth, 0.0);
    }
    let with = |up: UpChoice| {
        let mut cfg = config(Factors::All, 64);
        cfg.up = up;
        run_cpu(&scene, &cfg).poses
    };
    let (auto, z, minus_z) = (with(UpChoice::Auto), with(UpChoice::Axis(DVec3::Z)), with(UpChoice::Axis(DVec3::NEG_Z)));
    assert_eq!(auto, z, "the scene is z up: detected and given agree");
    let ankle_error = |poses: &[posefuse::poses::PoseFrame]| {
        let e: f64 = hidden.clone().map(|f| {
            let (p, g) = matched(&scene, poses, 0, f);
            (p[R_ANKLE] - g[R_ANKLE]).length()
        }).sum();
        e / hidden.len() as f64
    };
    let (right, wrong) = (ankle_error(&z), ankle_error(&minus_z));
    eprintln!("one-view ankle: {right:.3} m off with +z, {wrong:.3} m with -z");
    assert!(right < 0.08, "ankle {right:.3} m off with the right up");
    assert!(wrong > right + 0.1, "-z moved the ankle only to {wrong:.3} m (+z {right:.3})");
}
