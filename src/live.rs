//! Following a keypoint folder while a detector writes it (`posefuse live`): which frames have
//! arrived from every camera. A file counts once it has been seen twice with the same size
//! (a detector writing it in pieces is not read half-written); a frame is ready when every
//! camera's file has arrived, or `timeout` after its first file arrived (the cameras missing
//! then are said once each, and read as seeing nobody there, as the batch reader does).

use crate::error::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug)]
struct Seen {
    size: u64,
    /// When it was first seen at the size it has now: when its last byte arrived.
    since: Instant,
    /// Seen twice at that size: complete.
    whole: bool,
}

/// The files seen so far, per frame and camera.
pub struct Arrivals {
    pub cameras: Vec<PathBuf>,
    frames: BTreeMap<usize, Vec<Option<Seen>>>,
    /// Cameras already said to be missing a frame.
    said: BTreeSet<usize>,
    /// Frames before this are not looked at (already written).
    pub from: usize,
}

impl Arrivals {
    /// The camera folders of `dir` (as the batch reader finds them: names containing "json").
    pub fn new(dir: &std::path::Path, from: usize) -> Result<Arrivals> {
        let cameras = crate::io::camera_folders(dir, |n| n.to_lowercase().contains("json"))?;
        if cameras.is_empty() {
            return Err(Error::input(dir.display(), "no camera folders (sub-folders whose names contain \"json\") yet"));
        }
        Ok(Arrivals { cameras, frames: BTreeMap::new(), said: BTreeSet::new(), from })
    }

    /// Looks at every camera folder once; returns whether anything new was seen.
    pub fn poll(&mut self, now: Instant) -> bool {
        let mut news = false;
        for (c, dir) in self.cameras.iter().enumerate() {
            for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if !name.ends_with(".json") || name.starts_with('.') {
                    continue;
                }
                let Some(frame) = crate::io::last_number(&name).filter(|&f| f >= self.from) else { continue };
                let size = e.metadata().map(|m| m.len()).unwrap_or(0);
                let n = self.cameras.len();
                let slot = &mut self.frames.entry(frame).or_insert_with(|| vec![None; n])[c];
                match slot {
                    Some(s) if s.size == size => {
                        news |= !s.whole && size > 0;
                        s.whole |= size > 0;
                    }
                    _ => {
                        *slot = Some(Seen { size, since: now, whole: false });
                        news = true;
                    }
                }
            }
        }
        news
    }

    /// When a frame's last file arrived, if the frame is ready at `now`: every camera's file
    /// whole, or `timeout` after its first file with the files that are there whole.
    fn ready_at(cams: &[Option<Seen>], now: Instant, timeout: Duration) -> Option<Instant> {
        let there: Vec<&Seen> = cams.iter().flatten().collect();
        if there.iter().any(|s| !s.whole) {
            return None;
        }
        let last = there.iter().map(|s| s.since).max()?;
        if there.len() == cams.len() {
            return Some(last);
        }
        let first = there.iter().map(|s| s.since).min()?;
        (now >= first + timeout).then_some(last)
    }

    /// The frames from `from` on that are ready at `now`, in order, up to the first that is
    /// not, with when each one's last file arrived. A missing camera is said once.
    pub fn ready(&mut self, now: Instant, timeout: Duration) -> Vec<(usize, Instant)> {
        let mut out = Vec::new();
        let mut missing = Vec::new();
        for (&f, cams) in self.frames.range(self.from..) {
            match Self::ready_at(cams, now, timeout) {
                Some(t) => {
                    missing.extend(cams.iter().enumerate().filter(|(_, s)| s.is_none()).map(|(c, _)| (c, f)));
                    out.push((f, t));
                }
                None => break,
            }
        }
        for (c, f) in missing {
            if self.said.insert(c) {
                log::warn!("{}: no file for frame {f} after {:.1} s: frames it misses are processed with the other cameras (said once)", self.cameras[c].display(), timeout.as_secs_f64());
            }
        }
        out
    }

    /// Forget the frames before `f` (written).
    pub fn drop_before(&mut self, f: usize) {
        self.from = f;
        self.frames = self.frames.split_off(&f);
    }
}
