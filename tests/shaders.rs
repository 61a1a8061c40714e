//! Every shader is parsed and validated by naga (no adapter needed), and every struct shared
//! with WGSL has the size and field offsets naga lays out for its declaration.

use posefuse::bp::gpu::shader_source;
use std::mem::{offset_of, size_of};

fn stages() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "wgsl") {
            let name = path.file_stem().unwrap().to_string_lossy().to_string();
            out.push((name, std::fs::read_to_string(&path).unwrap()));
        }
    }
    out.sort();
    out
}

fn module(src: &str) -> naga::Module {
    naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)))
}

#[test]
fn every_shader_validates() {
    let all = stages();
    assert!(all.len() >= 6, "expected the common snippet and five stages, found {}", all.len());
    for (name, src) in &all {
        // Stages are compiled with common.wgsl in front; common.wgsl alone must validate too.
        let full = if name == "common" { src.clone() } else { shader_source(src) };
        let m = module(&full);
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&m)
            .unwrap_or_else(|e| panic!("shaders/{name}.wgsl: {}", e.emit_to_string(&full)));
        if name != "common" {
            assert!(m.entry_points.iter().any(|e| e.name == "main"), "shaders/{name}.wgsl has no main");
            // Each stage has a CPU twin of the same name.
            let twin = format!("{}/src/bp/cpu/{name}.rs", env!("CARGO_MANIFEST_DIR"));
            assert!(std::path::Path::new(&twin).exists(), "no CPU twin {twin}");
        }
    }
}

/// (size, member offsets) of a struct as naga lays it out.
fn layout(src: &str, name: &str) -> (u32, Vec<u32>) {
    let m = module(src);
    for (_, ty) in m.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                return (*span, members.iter().map(|mm| mm.offset).collect());
            }
        }
    }
    panic!("struct {name} not found");
}

#[test]
fn shared_structs_match_naga_layouts() {
    use posefuse::bp::types::*;
    use posefuse::camera::GpuCamera;
    let common = shader_source("");
    let data = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/data_term.wgsl")).unwrap();
    let data = shader_source(&data);
    let cases: Vec<(&str, &str, usize, Vec<usize>)> = vec![
        (&common, "BpParams", size_of::<BpParams>(), vec![
            offset_of!(BpParams, start), offset_of!(BpParams, count), offset_of!(BpParams, m), offset_of!(BpParams, power),
            offset_of!(BpParams, coef), offset_of!(BpParams, centre), offset_of!(BpParams, slot_base), offset_of!(BpParams, radius2),
            offset_of!(BpParams, damping), offset_of!(BpParams, mean_radius2), offset_of!(BpParams, parity), offset_of!(BpParams, total),
            offset_of!(BpParams, scratch_stride), offset_of!(BpParams, step_begin), offset_of!(BpParams, step_end), offset_of!(BpParams, _pad),
        ]),
        (&data, "DataParams", size_of::<DataParams>(), vec![
            offset_of!(DataParams, var_start), offset_of!(DataParams, var_count), offset_of!(DataParams, m), offset_of!(DataParams, joints),
            offset_of!(DataParams, chunk_first_frame), offset_of!(DataParams, frame_stride), offset_of!(DataParams, floor), offset_of!(DataParams, cameras),
        ]),
        (&data, "Camera", size_of::<GpuCamera>(), vec![
            offset_of!(GpuCamera, rt), offset_of!(GpuCamera, rt) + 16, offset_of!(GpuCamera, rt) + 32,
            offset_of!(GpuCamera, intrinsics), offset_of!(GpuCamera, dist), offset_of!(GpuCamera, dist_k3_r2max),
        ]),
        (&data, "MapInfo", size_of::<MapInfo>(), vec![
            offset_of!(MapInfo, width), offset_of!(MapInfo, height), offset_of!(MapInfo, inv_scale), offset_of!(MapInfo, offset),
            offset_of!(MapInfo, cells), offset_of!(MapInfo, _pad), offset_of!(MapInfo, _pad) + 4, offset_of!(MapInfo, _pad) + 8,
        ]),
        (&data, "PersonFrame", size_of::<PfInfo>(), vec![
            offset_of!(PfInfo, frame), offset_of!(PfInfo, cam_mask), offset_of!(PfInfo, n_cams), offset_of!(PfInfo, _pad),
        ]),
    ];
    for (src, name, size, offsets) in cases {
        let (nsize, noffsets) = layout(src, name);
        assert_eq!(nsize as usize, size, "{name}: size");
        assert_eq!(noffsets.iter().map(|&o| o as usize).collect::<Vec<_>>(), offsets, "{name}: offsets");
    }
}
