//! The frame rate of a keypoint recording, from the files that sit next to its detections:
//! OpenPose JSON carries none, and the temporal prior and the TRC timestamps depend on it.
//!
//! Looked for in the detections folder and its parent, in this order:
//! - `video_info.json`: `{"<camera>": {"fps": 60.0, ...}, ...}` (one entry per video, as the
//!   Pose2Sim demo in `../shared/datasets` ships it); every camera must agree;
//! - a Pose2Sim project's `Config.toml`: `[project] frame_rate = 60` (a number; Pose2Sim's
//!   `'auto'` reads the videos, which posefuse does not have).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The recorded frame rate and the file it came from; `None` when no such file is there.
pub fn detect(detections: &Path) -> Result<Option<(f32, PathBuf)>> {
    let dirs = [Some(detections), detections.parent()];
    for dir in dirs.into_iter().flatten() {
        let info = dir.join("video_info.json");
        if info.is_file() {
            return from_video_info(&info).map(|fps| Some((fps, info)));
        }
        let config = dir.join("Config.toml");
        if config.is_file() {
            if let Some(fps) = from_pose2sim_config(&config)? {
                return Ok(Some((fps, config)));
            }
        }
    }
    Ok(None)
}

fn checked(path: &Path, what: &str, fps: f64) -> Result<f32> {
    if fps.is_finite() && fps > 0.0 && fps < 10_000.0 {
        Ok(fps as f32)
    } else {
        Err(Error::input(path.display(), format!("{what}: frame rate {fps} is not a positive number of frames per second")))
    }
}

fn from_video_info(path: &Path) -> Result<f32> {
    let v: serde_json::Map<String, serde_json::Value> = super::read_json(path)?;
    let mut rates = Vec::new();
    for (camera, info) in &v {
        let fps = info.get("fps").and_then(serde_json::Value::as_f64);
        let fps = fps.ok_or_else(|| Error::input(path.display(), format!("camera {camera}: no numeric \"fps\"")))?;
        rates.push((camera.as_str(), checked(path, &format!("camera {camera}"), fps)?));
    }
    agreed(path, "cameras", &rates, 0.0)?.ok_or_else(|| Error::input(path.display(), "no camera entries"))
}

/// The frame rate every (camera, fps) of `rates` has, within `tolerance`; `None` for none, and
/// an error at `source` naming the first and one that differs, to 0.001 fps (`what`: who
/// disagrees).
pub(crate) fn agreed<T: Copy + Into<f64>>(source: &Path, what: &str, rates: &[(&str, T)], tolerance: f64) -> Result<Option<T>> {
    let Some(&(first_cam, first)) = rates.first() else { return Ok(None) };
    if let Some(&(cam, fps)) = rates.iter().find(|r| (r.1.into() - first.into()).abs() > tolerance) {
        let show = |v: T| (v.into() * 1000.0).round() / 1000.0;
        return Err(Error::input(source.display(), format!("{what} disagree on the frame rate ({first_cam} {} fps, {cam} {} fps); pass --fps", show(first), show(fps))));
    }
    Ok(Some(first))
}

fn from_pose2sim_config(path: &Path) -> Result<Option<f32>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc: toml::Table = text.parse().map_err(|e| Error::input(path.display(), format!("invalid TOML: {}", crate::error::toml_reason(&text, &e))))?;
    let rate = doc.get("project").and_then(|p| p.get("frame_rate"));
    match rate {
        Some(toml::Value::Integer(i)) => checked(path, "[project] frame_rate", *i as f64).map(Some),
        Some(toml::Value::Float(f)) => checked(path, "[project] frame_rate", *f).map(Some),
        _ => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("posefuse-fps-{name}-{}", std::process::id()));
        std::fs::create_dir_all(d.join("pose")).unwrap();
        d
    }

    #[test]
    fn reads_video_info_and_pose2sim_config_and_rejects_disagreement() {
        let d = folder("info");
        std::fs::write(d.join("video_info.json"), r#"{"cam01": {"fps": 60.0}, "cam02": {"fps": 60}}"#).unwrap();
        assert_eq!(detect(&d.join("pose")).unwrap(), Some((60.0, d.join("video_info.json"))));
        std::fs::write(d.join("video_info.json"), r#"{"cam01": {"fps": 60.0}, "cam02": {"fps": 30}}"#).unwrap();
        let err = detect(&d.join("pose")).unwrap_err().to_string();
        assert!(err.contains("video_info.json") && err.contains("cam02 30"), "{err}");
        std::fs::write(d.join("video_info.json"), r#"{"cam01": {"fps": "sixty"}}"#).unwrap();
        assert!(detect(&d.join("pose")).unwrap_err().to_string().contains("camera cam01"));

        let d = folder("config");
        std::fs::write(d.join("Config.toml"), "[project]\nframe_rate = 'auto'\n").unwrap();
        assert_eq!(detect(&d.join("pose")).unwrap(), None);
        std::fs::write(d.join("Config.toml"), "[project]\nframe_rate = 50\n").unwrap();
        assert_eq!(detect(&d.join("pose")).unwrap(), Some((50.0, d.join("Config.toml"))));
        std::fs::write(d.join("Config.toml"), "[project]\nframe_rate = -5\n").unwrap();
        assert!(detect(&d.join("pose")).is_err());
    }
}
