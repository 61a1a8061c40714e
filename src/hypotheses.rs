//! The state space: M candidate 3D points per (person, frame, joint), triangulated from
//! heat-map samples drawn in camera subsets (paper III.B).
//!
//! Subsets: with C cameras seeing the person, the cameras are ranked by the joint's strongest
//! heat-map value inside the person's region (ties by index) and the subsets are all pairs of
//! the best `max_pair_cameras` (4 by default) plus, for C >= 3, the set of all C cameras. C = 2
//! gives one subset of M samples and C = 3 the paper's three pairs and one triple of M/4 each;
//! C = 5 gives 6 pairs and the full set, not the 26 subsets of size >= 2, so the work per
//! variable stays bounded and every subset keeps enough samples to matter.
//!
//! The first hypothesis of each subset triangulates its cameras' heat-map modes (refined
//! between cells) instead of samples: without it every candidate carries the sampling noise of
//! the heat maps (a peak's width, 12 px on HD video), which no choice among them removes. On
//! the Pose2Sim demo it halves the jitter (10.8 vs 19.6 mm before the local mean of
//! `bp/cpu/argmax.rs`); on the synthetic scene MPJPE 30.3 vs 33.7 mm with the local mean.

use crate::body::NUM_JOINTS;
use crate::associate::PersonFrame;
use crate::camera::{Ray, triangulate};
use crate::heatmap::{HeatMaps, MapLayout, RegionPmf};
use crate::rng;
use crate::scene::Scene;
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HypConfig {
    /// M, hypotheses per variable; a multiple of 8 (the BP kernels sum in 8 lanes).
    pub m: usize,
    pub seed: u64,
    /// The person's 2D box is enlarged by this fraction of its larger side on every side.
    pub region_margin: f32,
    pub max_pair_cameras: usize,
}

impl Default for HypConfig {
    fn default() -> Self {
        HypConfig { m: 64, seed: 0, region_margin: 0.15, max_pair_cameras: 4 }
    }
}

/// Camera subsets (as indices into `ranked`, best first).
pub fn subsets(ranked: usize, max_pair: usize) -> Vec<Vec<usize>> {
    let k = ranked.min(max_pair);
    let mut out = Vec::new();
    for a in 0..k {
        for b in a + 1..k {
            out.push(vec![a, b]);
        }
    }
    if ranked >= 3 {
        out.push((0..ranked).collect());
    }
    out
}

fn region(scene: &Scene, f: usize, cam: usize, det: usize, margin: f32) -> [f32; 4] {
    let d = &scene.detections[cam][f][det];
    let b = d.bbox().unwrap_or([0.0, 0.0, scene.cameras[cam].width as f32, scene.cameras[cam].height as f32]);
    let m = margin * (b[2] - b[0]).max(b[3] - b[1]) + 2.0 * scene.layouts[cam].scale;
    [b[0] - m, b[1] - m, b[2] + m, b[3] + m]
}

/// Hypotheses for every variable: `[V * M]` points (x, y, z, 0) in metres.
pub fn generate(scene: &Scene, pfs: &[PersonFrame], cfg: &HypConfig) -> crate::Result<Vec<[f32; 4]>> {
    let mut out = vec![[0.0f32; 4]; pfs.len() * NUM_JOINTS * cfg.m];
    generate_into(scene, &scene.heat_chunk(0, scene.frames)?, pfs, cfg, &mut out);
    Ok(out)
}

/// Hypotheses of `pfs`, all of whose frames lie in the heat-map chunk `heat`, into `out`.
pub fn generate_into(scene: &Scene, heat: &HeatMaps, pfs: &[PersonFrame], cfg: &HypConfig, out: &mut [[f32; 4]]) {
    let m = cfg.m;
    let base = heat.first_frame - scene.first_frame;
    out.par_chunks_mut(NUM_JOINTS * m).zip(pfs.par_iter()).for_each(|(chunk, pf)| {
        let f = pf.frame;
        let hf = f - base;
        let frame_abs = (scene.first_frame + f) as u64;
        let regions: Vec<[f32; 4]> = pf.views.iter().map(|&(c, k)| region(scene, f, c, k, cfg.region_margin)).collect();
        // Where the person is, for the rare sample whose rays are parallel.
        let centre_rays: Vec<Ray> = pf
            .views
            .iter()
            .zip(&regions)
            .map(|(&(c, _), r)| scene.cameras[c].ray(DVec2::new(((r[0] + r[2]) / 2.0) as f64, ((r[1] + r[3]) / 2.0) as f64)))
            .collect();
        let centre = triangulate(&centre_rays).unwrap_or(DVec3::ZERO);
        for j in 0..NUM_JOINTS {
            // (view index, pmf or None for "no evidence: sample uniformly in the region")
            let mut ranked: Vec<(usize, Option<RegionPmf>)> = pf
                .views
                .iter()
                .enumerate()
                .map(|(vi, &(c, _))| (vi, RegionPmf::new(heat.map(hf, c, j), heat.layouts[c], regions[vi])))
                .collect();
            ranked.sort_by(|a, b| {
                let pa = a.1.as_ref().map_or(0.0, |p| p.peak);
                let pb = b.1.as_ref().map_or(0.0, |p| p.peak);
                pb.total_cmp(&pa).then(a.0.cmp(&b.0))
            });
            let subs = subsets(ranked.len(), cfg.max_pair_cameras);
            let (base, extra) = (m / subs.len(), m % subs.len());
            let mut s_idx = 0usize;
            for (si, sub) in subs.iter().enumerate() {
                let n = base + usize::from(si < extra);
                for k in 0..n {
                    let mut point = None;
                    for attempt in 0..4u64 {
                        let rays: Vec<Ray> = sub
                            .iter()
                            .map(|&r| {
                                let (vi, pmf) = &ranked[r];
                                let cam = pf.views[*vi].0;
                                let key = |w: u64| [frame_abs, pf.person as u64, j as u64, s_idx as u64, attempt, cam as u64, w];
                                let u = |w: u64| rng::uniform(cfg.seed, &key(w));
                                let layout: MapLayout = heat.layouts[cam];
                                let px = match pmf {
                                    Some(p) if k == 0 && attempt == 0 => p.mode,
                                    Some(p) => p.sample(layout, u(0), u(1), u(2)),
                                    None => {
                                        let g = regions[*vi];
                                        [g[0] as f64 + (g[2] - g[0]) as f64 * u(1), g[1] as f64 + (g[3] - g[1]) as f64 * u(2)]
                                    }
                                };
                                scene.cameras[cam].ray(DVec2::new(px[0], px[1]))
                            })
                            .collect();
                        point = triangulate(&rays);
                        if point.is_some() {
                            break;
                        }
                    }
                    let p = point.unwrap_or(centre);
                    chunk[j * m + s_idx] = [p.x as f32, p.y as f32, p.z as f32, 0.0];
                    s_idx += 1;
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_follow_the_paper_and_stay_bounded() {
        assert_eq!(subsets(2, 4), vec![vec![0, 1]]);
        assert_eq!(subsets(3, 4).len(), 4); // three pairs and the triple
        assert_eq!(subsets(5, 4).len(), 7);
        assert_eq!(subsets(16, 4).len(), 7);
    }
}
