//! `viewer.html`: one self-contained page (no network access: the script and the data are
//! inlined) that plays a reconstruction in the browser: skeletons per person in their
//! colours, joints shaded by confidence, the cameras as frusta, the floor, a timeline with
//! play/pause and frame stepping, and the identity and frame shown. Drawn on a 2D canvas with
//! its own perspective projection (no WebGL, so it renders the same in headless browsers).
//! `#index=N` in the address opens it at the N-th frame (0 = the first).
//!
//! The data is y up, metres (`up::Up::to_y_up`), coordinates rounded to 0.1 mm: about 0.5 MB per
//! 1,000 person-frames.

use crate::model::body::{HEAD_TOP, L_ANKLE, NUM_JOINTS, R_ANKLE};
use crate::model::camera::Camera;
use crate::poses::PoseFrame;
use crate::output::up::Up;
use glam::DVec3;
use serde_json::{Value, json};
use std::collections::BTreeMap;

const TEMPLATE: &str = include_str!("viewer.html");
const SLOT: &str = "/*POSEFUSE_DATA*/";
/// Depth of a camera's drawn frustum, metres.
const FRUSTUM_M: f64 = 0.4;
/// The floor is drawn this far below the lowest ankles (the ankle joint's height).
const ANKLE_HEIGHT_M: f64 = 0.07;

fn round(v: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (v * s).round() / s
}

fn point(v: DVec3) -> Value {
    json!([round(v.x, 4), round(v.y, 4), round(v.z, 4)])
}

/// The page for `poses` seen by `cameras`, at `fps`.
pub fn html(poses: &[PoseFrame], cameras: &[Camera], fps: f32, up: &Up) -> String {
    let m = up.to_y_up();
    let y_up = |p: DVec3| m * p;
    let mut by_frame: BTreeMap<usize, Vec<&PoseFrame>> = BTreeMap::new();
    for p in poses {
        by_frame.entry(p.frame).or_default().push(p);
    }
    let mut placed: Vec<DVec3> = Vec::new();
    let mut ankles: Vec<f64> = Vec::new();
    let mut frames = Vec::new();
    if let (Some(&first), Some(&last)) = (by_frame.keys().next(), by_frame.keys().last()) {
        for f in first..=last {
            let people: Vec<Value> = by_frame.get(&f).map(Vec::as_slice).unwrap_or(&[]).iter().map(|p| {
                let joints: Vec<Value> = (0..NUM_JOINTS).map(|k| {
                    let j = p.joints[k];
                    if !j[..3].iter().all(|v| v.is_finite()) {
                        return Value::Null;
                    }
                    let w = y_up(DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64));
                    placed.push(w);
                    if k == R_ANKLE || k == L_ANKLE {
                        ankles.push(w.y);
                    }
                    json!([round(w.x, 4), round(w.y, 4), round(w.z, 4), round(j[3] as f64, 2)])
                }).collect();
                json!({"id": p.person, "joints": joints})
            }).collect();
            frames.push(json!({"frame": f, "people": people}));
        }
    }
    // Where to look: the median of the joints; how far: far enough to see them and the cameras.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let centre = DVec3::new(median(placed.iter().map(|p| p.x).collect()), median(placed.iter().map(|p| p.y).collect()), median(placed.iter().map(|p| p.z).collect()));
    let mut spread: Vec<f64> = placed.iter().map(|p| (*p - centre).length()).collect();
    spread.sort_by(f64::total_cmp);
    let cameras_far = cameras.iter().map(|c| (y_up(c.centre()) - centre).length()).fold(0.0, f64::max);
    let extent = spread.get(spread.len() * 95 / 100).copied().unwrap_or(1.0).max(cameras_far).max(1.0);
    let floor = match ankles.is_empty() {
        false => {
            ankles.sort_by(f64::total_cmp);
            ankles[ankles.len() / 20] - ANKLE_HEIGHT_M
        }
        true => placed.iter().map(|p| p.y).fold(f64::INFINITY, f64::min).min(centre.y) - ANKLE_HEIGHT_M,
    };
    let cams: Vec<Value> = cameras.iter().map(|c| {
        let r = c.r();
        let corners: Vec<Value> = [(0.0, 0.0), (c.width as f64, 0.0), (c.width as f64, c.height as f64), (0.0, c.height as f64)].iter().map(|&(u, v)| {
            let dir = DVec3::new((u - c.cx) / c.fx, (v - c.cy) / c.fy, 1.0) * FRUSTUM_M;
            point(y_up(c.centre() + r.transpose() * dir))
        }).collect();
        json!({"name": c.name, "centre": point(y_up(c.centre())), "corners": corners})
    }).collect();
    let data = json!({
        "fps": fps,
        "frames": frames,
        "cameras": cams,
        "bones": crate::model::body::BONES,
        "head": HEAD_TOP,
        // The people's colours, as the overlays draw them.
        "colours": crate::output::overlay::PALETTE.map(|c| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])),
        "centre": point(centre),
        "extent": round(extent, 3),
        "floor": round(if floor.is_finite() { floor } else { 0.0 }, 4),
        "up": up.name,
    });
    // Inside <script>, "</" would end the element (a camera named "</script>").
    TEMPLATE.replacen(SLOT, &data.to_string().replace("</", "<\\/"), 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_data_is_inlined_and_cannot_close_its_script() {
        let mut j = [[0.0f32, 0.0, 1.0, 1.0]; NUM_JOINTS];
        j[3][0] = f32::NAN;
        let poses = [PoseFrame { person: 2, frame: 10, joints: j, views: [1; NUM_JOINTS] }, PoseFrame { person: 2, frame: 12, joints: j, views: [1; NUM_JOINTS] }];
        let cam = Camera::look_at("</script><b>", DVec3::new(3.0, 0.0, 1.5), DVec3::ZERO, (640, 480), 500.0);
        let page = html(&poses, &[cam], 30.0, &Up::given(DVec3::Z));
        assert!(!page.contains(SLOT) && !page.contains("http://") && !page.contains("https://") && !page.contains("src="));
        let start = page.find("application/json\">").unwrap() + "application/json\">".len();
        let end = start + page[start..].find("</script>").unwrap();
        let data: Value = serde_json::from_str(&page[start..end].replace("<\\/", "</")).unwrap();
        // Frames 10..12 with 11 empty; the gap joint null; z up became y.
        assert_eq!(data["frames"].as_array().unwrap().len(), 3);
        assert_eq!(data["frames"][1]["people"].as_array().unwrap().len(), 0);
        assert!(data["frames"][0]["people"][0]["joints"][3].is_null());
        assert_eq!(data["frames"][0]["people"][0]["joints"][0], json!([0.0, 1.0, 0.0, 1.0]));
        assert_eq!(data["cameras"][0]["name"], "</script><b>");
    }
}
