//! OpenPose BODY_25 confidence-map peaks with part-affinity scores, per camera and frame, as
//! `shared/datasets/shelf/shelf_detections_body25.json.gz` holds them (gzip JSON; FORMAT.md
//! there): `views[c].frames[i] = {frame, joints: 25 lists of [x, y, score], pafs: 26 matrices}`.

use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
struct File {
    paf_pairs: Vec<[usize; 2]>,
    views: Vec<View>,
}

#[derive(Deserialize)]
struct View {
    camera: usize,
    frames: Vec<PeakFrame>,
}

#[derive(Clone, Debug, Deserialize)]
pub struct PeakFrame {
    pub frame: usize,
    /// 25 lists of candidates (x px, y px, score).
    pub joints: Vec<Vec<[f32; 3]>>,
    /// Per PAF pair k: n_cand(pair.0) x n_cand(pair.1) raw scores.
    pub pafs: Vec<Vec<Vec<f32>>>,
}

pub struct Body25Peaks {
    pub paf_pairs: Vec<[usize; 2]>,
    /// `views[camera][frame index]`, cameras in id order, frames consecutive.
    pub views: Vec<Vec<PeakFrame>>,
    pub first_frame: usize,
}

pub fn read(path: &Path) -> Result<Body25Peaks> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader: Box<dyn std::io::Read> = if path.extension().is_some_and(|e| e == "gz") { Box::new(flate2::read::GzDecoder::new(f)) } else { Box::new(f) };
    let file: File = serde_json::from_reader(std::io::BufReader::new(reader)).map_err(|e| Error::input(path.display(), format!("invalid or truncated detections: {e}")))?;
    let bad = |m: String| Err(Error::input(path.display(), m));
    if file.paf_pairs.iter().any(|p| p[0] >= 25 || p[1] >= 25) {
        return bad("a PAF pair names a joint outside BODY_25's 25".into());
    }
    let mut views = file.views;
    // OpenPose's confidence maps overshoot 1 a little (Shelf has peaks up to 1.04): scores up to
    // 1.5 are clamped to 1, the top of a heat map; anything larger is rejected below.
    for v in views.iter_mut() {
        for fr in v.frames.iter_mut() {
            for c in fr.joints.iter_mut().flatten() {
                if c[2] > 1.0 && c[2] <= 1.5 {
                    c[2] = 1.0;
                }
            }
        }
    }
    views.sort_by_key(|v| v.camera);
    if views.is_empty() {
        return bad("no camera views".into());
    }
    for (i, v) in views.iter().enumerate() {
        if v.camera != i {
            return bad(format!("camera ids should be 0..{}, found {}", views.len() - 1, v.camera));
        }
    }
    let first = views[0].frames.first().map_or(0, |f| f.frame);
    let n = views[0].frames.len();
    for v in &views {
        if v.frames.len() != n {
            return bad(format!("camera {} has {} frames, camera 0 has {n}", v.camera, v.frames.len()));
        }
        for (i, fr) in v.frames.iter().enumerate() {
            let at = format!("camera {}, frame {}", v.camera, fr.frame);
            if fr.frame != first + i {
                return bad(format!("{at}: expected frame {} (frames must be consecutive)", first + i));
            }
            if fr.joints.len() != 25 {
                return bad(format!("{at}: {} joint lists, expected 25 (BODY_25)", fr.joints.len()));
            }
            if fr.pafs.len() != file.paf_pairs.len() {
                return bad(format!("{at}: {} PAF matrices, expected {}", fr.pafs.len(), file.paf_pairs.len()));
            }
            for (j, list) in fr.joints.iter().enumerate() {
                if list.iter().flatten().any(|x| !x.is_finite()) || list.iter().any(|c| !(0.0..=1.0).contains(&c[2])) {
                    return bad(format!("{at}, joint {j}: a candidate is not finite or its score is outside [0, 1]"));
                }
            }
            for (k, m) in fr.pafs.iter().enumerate() {
                let [a, b] = file.paf_pairs[k];
                if m.len() != fr.joints[a].len() || m.iter().any(|r| r.len() != fr.joints[b].len() || r.iter().any(|x| !x.is_finite())) {
                    return bad(format!("{at}, PAF {k}: matrix does not match {}x{} candidates or holds a non-finite value", fr.joints[a].len(), fr.joints[b].len()));
                }
            }
        }
    }
    Ok(Body25Peaks { paf_pairs: file.paf_pairs, views: views.into_iter().map(|v| v.frames).collect(), first_frame: first })
}
