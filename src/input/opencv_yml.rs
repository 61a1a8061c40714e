//! EasyMocap's calibration: OpenCV FileStorage YAML files `intri.yml` and `extri.yml` in one
//! folder (`--calib` names either). Per camera name listed under `names`:
//! - intri.yml: `K_<name>` (3x3, px), `dist_<name>` (1x5 or 5x1: k1, k2, p1, p2, k3), and where
//!   newer EasyMocap writes them, `H_<name>`, `W_<name>` (image size, px);
//! - extri.yml: `Rot_<name>` (3x3) or `R_<name>` (Rodrigues 3x1), and `T_<name>` (3x1,
//!   metres), world to camera: x_cam = R X + T.
//!
//! Only this subset of FileStorage is read: scalars, `names` lists (inline or block) and
//! `!!opencv-matrix` maps with `rows`, `cols`, `dt`, `data` (possibly over several lines).
//! Without `H_`/`W_` the image size is taken as twice the principal point, and said so.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Scalar(String),
    List(Vec<String>),
    /// Values in row order (rows x cols checked on parsing).
    Matrix(Vec<f64>),
}

fn unquote(s: &str) -> String {
    s.trim().trim_matches('"').trim_matches('\'').to_string()
}

/// The top-level entries of one FileStorage YAML file.
fn parse(path: &Path) -> Result<BTreeMap<String, Node>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |line: usize, m: String| Error::input(path.display(), format!("line {}: {m}", line + 1));
    let lines: Vec<&str> = text.lines().collect();
    let mut out = BTreeMap::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        let t = line.trim();
        if t.is_empty() || t.starts_with('%') || t == "---" || t.starts_with('#') {
            i += 1;
            continue;
        }
        if line.starts_with(' ') || line.starts_with('-') {
            return Err(bad(i, format!("unexpected indented line \"{t}\"")));
        }
        let (key, rest) = t.split_once(':').ok_or_else(|| bad(i, format!("expected \"key: value\", got \"{t}\"")))?;
        let (key, rest) = (key.trim().to_string(), rest.trim());
        i += 1;
        let node = if rest.starts_with("!!opencv-matrix") {
            let mut fields: BTreeMap<&str, String> = BTreeMap::new();
            while i < lines.len() && lines[i].starts_with(' ') {
                let (k, v) = lines[i].trim().split_once(':').ok_or_else(|| bad(i, format!("{key}: expected \"field: value\"")))?;
                let mut v = v.trim().to_string();
                if k.trim() == "data" {
                    while !v.contains(']') {
                        i += 1;
                        let more = lines.get(i).filter(|l| l.starts_with(' ')).ok_or_else(|| bad(i - 1, format!("{key}: data is not closed by ']'")))?;
                        v.push(' ');
                        v.push_str(more.trim());
                    }
                }
                fields.insert(k.trim(), v);
                i += 1;
            }
            let int = |f: &str| -> Result<usize> {
                let v = fields.get(f).ok_or_else(|| Error::input(path.display(), format!("{key}: no {f}")))?;
                v.parse().map_err(|_| Error::input(path.display(), format!("{key}: {f} \"{v}\" is not a count")))
            };
            let (rows, cols) = (int("rows")?, int("cols")?);
            let raw = fields.get("data").ok_or_else(|| Error::input(path.display(), format!("{key}: no data")))?;
            let inner = raw.trim().trim_start_matches('[').trim_end_matches(']');
            let data: Vec<f64> = inner
                .split(',')
                .filter(|s| !s.trim().is_empty())
                .map(|s| s.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| Error::input(path.display(), format!("{key}: data holds a value that is not a finite number")))?;
            if data.len() != rows * cols {
                return Err(Error::input(path.display(), format!("{key}: {rows} x {cols} matrix with {} values", data.len())));
            }
            Node::Matrix(data)
        } else if rest.starts_with('[') {
            Node::List(rest.trim_start_matches('[').trim_end_matches(']').split(',').map(unquote).filter(|s| !s.is_empty()).collect())
        } else if rest.is_empty() {
            let mut items = Vec::new();
            while i < lines.len() && lines[i].trim_start().starts_with('-') {
                items.push(unquote(lines[i].trim_start().trim_start_matches('-')));
                i += 1;
            }
            Node::List(items)
        } else {
            Node::Scalar(unquote(rest))
        };
        out.insert(key, node);
    }
    Ok(out)
}

pub fn read(path: &Path) -> Result<Vec<Camera>> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let (intri_path, extri_path) = (dir.join("intri.yml"), dir.join("extri.yml"));
    let (intri, extri) = (parse(&intri_path)?, parse(&extri_path)?);
    let Some(Node::List(names)) = intri.get("names") else {
        return Err(Error::input(intri_path.display(), "no `names` list of cameras"));
    };
    if names.is_empty() {
        return Err(Error::input(intri_path.display(), "the `names` list is empty"));
    }
    let matrix = |file: &BTreeMap<String, Node>, p: &Path, key: String, len: usize| -> Result<Option<Vec<f64>>> {
        match file.get(&key) {
            None => Ok(None),
            Some(Node::Matrix(data)) if data.len() == len => Ok(Some(data.clone())),
            Some(Node::Matrix(data)) if key.starts_with("dist_") && (4..=5).contains(&data.len()) => Ok(Some(data.clone())),
            Some(_) => Err(Error::input(p.display(), format!("{key} is not a matrix of {len} values"))),
        }
    };
    let need = |v: Option<Vec<f64>>, p: &Path, key: String| v.ok_or_else(|| Error::input(p.display(), format!("camera {}: no {key}", &key[key.find('_').map_or(0, |i| i + 1)..])));
    let mut out = Vec::new();
    for name in names {
        let k = need(matrix(&intri, &intri_path, format!("K_{name}"), 9)?, &intri_path, format!("K_{name}"))?;
        let d = need(matrix(&intri, &intri_path, format!("dist_{name}"), 5)?, &intri_path, format!("dist_{name}"))?;
        let rotation = match matrix(&extri, &extri_path, format!("Rot_{name}"), 9)? {
            Some(r) => [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
            None => {
                let r = need(matrix(&extri, &extri_path, format!("R_{name}"), 3)?, &extri_path, format!("Rot_{name} or R_{name}"))?;
                let m = super::calib_toml::rodrigues([r[0], r[1], r[2]]);
                [m.row(0).into(), m.row(1).into(), m.row(2).into()]
            }
        };
        let t = need(matrix(&extri, &extri_path, format!("T_{name}"), 3)?, &extri_path, format!("T_{name}"))?;
        let scalar = |key: String| match intri.get(&key) {
            Some(Node::Scalar(s)) => s.parse::<f64>().ok().filter(|v| *v >= 1.0).map(|v| v.round() as u32),
            _ => None,
        };
        let (width, height) = match (scalar(format!("W_{name}")), scalar(format!("H_{name}"))) {
            (Some(w), Some(h)) => (w, h),
            _ => {
                let (w, h) = ((2.0 * k[2]).round().max(1.0) as u32, (2.0 * k[5]).round().max(1.0) as u32);
                log::warn!("{}: no H_{name} / W_{name}; image size taken as twice the principal point, {w} x {h}", intri_path.display());
                (w, h)
            }
        };
        let mut dist = [0.0; 5];
        dist[..d.len()].copy_from_slice(&d);
        out.push(Camera { name: name.clone(), width, height, fx: k[0], fy: k[4], cx: k[2], cy: k[5], dist, rotation, translation: [t[0], t[1], t[2]] });
    }
    Ok(out)
}

/// Cameras as EasyMocap's `intri.yml` and `extri.yml` (with H_ / W_), for round trips.
pub fn to_strings(cameras: &[Camera]) -> (String, String) {
    let mat = |key: &str, rows: usize, cols: usize, v: &[f64]| {
        let data: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
        format!("{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n", data.join(", "))
    };
    let names: String = cameras.iter().map(|c| format!("   - \"{}\"\n", c.name)).collect();
    let (mut intri, mut extri) = (format!("%YAML:1.0\n---\nnames:\n{names}"), format!("%YAML:1.0\n---\nnames:\n{names}"));
    for c in cameras {
        intri += &mat(&format!("K_{}", c.name), 3, 3, &[c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]);
        intri += &mat(&format!("dist_{}", c.name), 1, 5, &c.dist);
        intri += &format!("H_{}: {}\nW_{}: {}\n", c.name, c.height, c.name, c.width);
        extri += &mat(&format!("R_{}", c.name), 3, 1, &super::calib_toml::rodrigues_of(c.rotation));
        extri += &mat(&format!("Rot_{}", c.name), 3, 3, &c.rotation.concat());
        extri += &mat(&format!("T_{}", c.name), 3, 1, &c.translation);
    }
    (intri, extri)
}
