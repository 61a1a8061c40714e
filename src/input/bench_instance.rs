//! The BP benchmark instances of `shared/bench` (NumPy .npz): one person, T frames, N = 14
//! joints, M hypotheses, given data term; and the reference beliefs stored beside them.

use crate::error::{Error, Result};
use std::path::Path;

pub struct Instance {
    pub frames: usize,
    pub joints: usize,
    pub m: usize,
    /// [T * N * M] points (x, y, z, 0), metres.
    pub positions: Vec<[f32; 4]>,
    /// [T * N * M] natural-log potentials.
    pub unary: Vec<f32>,
    /// [T * N] ground-truth points.
    pub gt: Vec<[f32; 3]>,
    /// Left/right joint pairs of this instance's joint order.
    pub pairs: Vec<(usize, usize)>,
}

fn array(path: &Path, npz: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, name: &str, shape: &[u64]) -> Result<Vec<f32>> {
    let bad = |m: String| Error::input(path.display(), m);
    let npy = npz.by_name(name).map_err(|e| bad(format!("{name}: {e}")))?.ok_or_else(|| bad(format!("no array \"{name}\"")))?;
    if npy.shape() != shape {
        return Err(bad(format!("{name} has shape {:?}, expected {shape:?}", npy.shape())));
    }
    // float32, or float64 (the f64 reference files) narrowed to f32.
    if npy.dtype() == npyz::DType::Plain("<f8".parse().unwrap()) {
        return Ok(npy.into_vec::<f64>().map_err(|e| bad(format!("{name}: {e}")))?.into_iter().map(|v| v as f32).collect());
    }
    npy.into_vec::<f32>().map_err(|e| bad(format!("{name}: {e}")))
}

fn open(path: &Path) -> Result<npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    npyz::npz::NpzArchive::new(std::io::BufReader::new(f)).map_err(|e| Error::input(path.display(), format!("not a .npz archive: {e}")))
}

fn shape_of(path: &Path, npz: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, name: &str) -> Result<Vec<u64>> {
    let npy = npz.by_name(name).map_err(|e| Error::input(path.display(), format!("{name}: {e}")))?;
    Ok(npy.ok_or_else(|| Error::input(path.display(), format!("no array \"{name}\"")))?.shape().to_vec())
}

pub fn read(path: &Path) -> Result<Instance> {
    let mut npz = open(path)?;
    let s = shape_of(path, &mut npz, "positions")?;
    if s.len() != 4 || s[3] != 3 || s[2] % 8 != 0 {
        return Err(Error::input(path.display(), format!("positions have shape {s:?}, expected [T, N, M, 3] with M a multiple of 8")));
    }
    let (t, n, m) = (s[0] as usize, s[1] as usize, s[2] as usize);
    let pos = array(path, &mut npz, "positions", &s)?;
    let unary = array(path, &mut npz, "unary", &s[..3])?;
    let gt = array(path, &mut npz, "gt", &[s[0], s[1], 3])?;
    if pos.iter().chain(&unary).chain(&gt).any(|v| !v.is_finite()) {
        return Err(Error::input(path.display(), "a value is not finite"));
    }
    Ok(Instance {
        frames: t,
        joints: n,
        m,
        positions: pos.chunks_exact(3).map(|p| [p[0], p[1], p[2], 0.0]).collect(),
        unary,
        gt: gt.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        // shared/bench/README.md: head_top, neck, r_shoulder, r_elbow, r_wrist, l_shoulder, ...
        pairs: vec![(2, 5), (3, 6), (4, 7), (8, 11), (9, 12), (10, 13)],
    })
}

/// The normalised beliefs (`marg`, [T * N * M]) of a reference file.
pub fn read_reference(path: &Path, inst: &Instance) -> Result<Vec<f32>> {
    let mut npz = open(path)?;
    array(path, &mut npz, "marg", &[inst.frames as u64, inst.joints as u64, inst.m as u64])
}
