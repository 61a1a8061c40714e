//! Following a keypoint folder while a detector writes it (`posefuse live`): which frames have
//! arrived from every camera. A file counts once it has been seen twice with the same size
//! (a detector writing it in pieces is not read half-written; one that pauses longer than a
//! poll is caught by the reader, and `posefuse live` reads again); a frame is ready when every
//! camera's file has arrived, or `timeout` after its first file arrived (the cameras missing
//! then are said once each, and read as seeing nobody there, as the batch reader does). The
//! camera folders are listed again on every look, so that one the detector makes late is
//! waited for like the others rather than read unawaited by each step's reader; a file that
//! is gone at a look (a detector removing old files) no longer counts, and a frame left with
//! none is lost (`take_lost`).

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
    /// The keypoint folder, looked at again on every poll: a camera folder the detector
    /// creates later joins (its frames are then waited for as the others' are).
    dir: PathBuf,
    pub cameras: Vec<PathBuf>,
    frames: BTreeMap<usize, Vec<Option<Seen>>>,
    /// Cameras already said to be missing a frame.
    said: BTreeSet<usize>,
    /// Frames before this are not looked at (already written).
    pub from: usize,
    /// The earliest frame with a file in any camera folder at the last poll, written or not:
    /// a detector that removes old files leaves nothing before it to read.
    pub earliest: Option<usize>,
    /// Frames not yet written whose every file was removed (`take_lost`).
    lost: Vec<usize>,
}

impl Arrivals {
    /// The camera folders of `dir` (as the batch reader finds them: names containing "json").
    pub fn new(dir: &std::path::Path, from: usize) -> Result<Arrivals> {
        let cameras = crate::input::camera_folders(dir, |n| n.to_lowercase().contains("json"))?;
        if cameras.is_empty() {
            return Err(Error::input(dir.display(), "no camera folders (sub-folders whose names contain \"json\") yet"));
        }
        Ok(Arrivals { dir: dir.to_path_buf(), cameras, frames: BTreeMap::new(), said: BTreeSet::new(), from, earliest: None, lost: Vec::new() })
    }

    /// Camera folders that appeared since the last look join, each said once. Returns whether
    /// any did.
    fn rescan(&mut self) -> bool {
        // A folder that cannot be listed just now is looked at again at the next poll.
        let Ok(folders) = crate::input::camera_folders(&self.dir, |n| n.to_lowercase().contains("json")) else { return false };
        let mut news = false;
        for f in folders {
            if !self.cameras.contains(&f) {
                log::info!("{}: a new camera folder, followed from frame {}", f.display(), self.from);
                self.cameras.push(f);
                for cams in self.frames.values_mut() {
                    cams.push(None);
                }
                news = true;
            }
        }
        news
    }

    /// Looks at every camera folder once; returns whether anything new was seen.
    pub fn poll(&mut self, now: Instant) -> bool {
        let mut news = self.rescan();
        let mut earliest = None;
        // (frame, camera) of the files listed, and which folders could be listed.
        let (mut listed, mut looked) = (BTreeSet::new(), vec![false; self.cameras.len()]);
        for (c, dir) in self.cameras.iter().enumerate() {
            let Ok(entries) = std::fs::read_dir(dir) else { continue };
            looked[c] = true;
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if !name.ends_with(".json") || name.starts_with('.') {
                    continue;
                }
                let Some(frame) = crate::input::last_number(&name) else { continue };
                earliest = Some(earliest.map_or(frame, |f: usize| f.min(frame)));
                if frame < self.from {
                    continue;
                }
                listed.insert((frame, c));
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
        self.earliest = earliest;
        // A file seen before and gone now (a detector removing old files) is not there to read:
        // its camera is missing from that frame, and a frame left with no file is lost.
        let mut gone = Vec::new();
        for (&f, cams) in self.frames.iter_mut() {
            for (c, slot) in cams.iter_mut().enumerate() {
                if looked[c] && slot.is_some() && !listed.contains(&(f, c)) {
                    *slot = None;
                }
            }
            if cams.iter().all(Option::is_none) {
                gone.push(f);
            }
        }
        for f in gone {
            self.frames.remove(&f);
            self.lost.push(f);
        }
        news
    }

    /// The frames lost since the last call (every file removed before it was written), in order.
    pub fn take_lost(&mut self) -> Vec<usize> {
        let mut lost = std::mem::take(&mut self.lost);
        lost.sort();
        lost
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera folder the detector makes after live started is followed: the frames it has
    /// not delivered wait for it (up to the timeout) instead of being read without it.
    #[test]
    fn a_camera_folder_made_later_is_waited_for() {
        let dir = std::env::temp_dir().join(format!("posefuse-arrivals-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let write = |cam: &str, f: usize| {
            std::fs::create_dir_all(dir.join(cam)).unwrap();
            std::fs::write(dir.join(cam).join(format!("{cam}_{f:012}_keypoints.json")), "{\"people\": []}").unwrap();
        };
        write("cam1_json", 0);
        let mut arrivals = Arrivals::new(&dir, 0).unwrap();
        let (t0, timeout) = (Instant::now(), Duration::from_secs(2));
        assert!(arrivals.poll(t0));
        arrivals.poll(t0);
        assert_eq!(arrivals.ready(t0, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [0]);
        arrivals.drop_before(1);

        write("cam1_json", 1);
        write("cam2_json", 2);
        assert!(arrivals.poll(t0));
        arrivals.poll(t0);
        assert_eq!(arrivals.cameras.len(), 2);
        // Frame 1 has cam1's file only, frame 2 cam2's: neither is ready before the timeout,
        // both are after it (each without the camera it misses).
        assert!(arrivals.ready(t0, timeout).is_empty());
        assert_eq!(arrivals.ready(t0 + timeout, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1, 2]);
        write("cam2_json", 1);
        arrivals.poll(t0);
        arrivals.poll(t0);
        assert_eq!(arrivals.ready(t0, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1]);
        // Frame 2's one file removed before it was written: the frame is lost, not waited for.
        std::fs::remove_file(dir.join("cam2_json").join(format!("cam2_json_{:012}_keypoints.json", 2))).unwrap();
        arrivals.poll(t0);
        assert_eq!(arrivals.take_lost(), [2]);
        assert_eq!(arrivals.ready(t0 + timeout, timeout).iter().map(|r| r.0).collect::<Vec<_>>(), [1]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
