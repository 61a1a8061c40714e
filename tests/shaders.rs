//! The shaders without an adapter: every one parses and validates with naga; each stage's
//! binding list (`bp/gpu/<stage>.rs`, from which the engine builds its bind groups) is the
//! shader's own, name, order and access as naga reflects them; its CPU twin takes the same
//! bindings in the same order; the constants emitted from Rust read back bit for bit; and every
//! struct shared with WGSL has the size and field offsets naga lays out for its declaration.

use posefuse::bp::gpu::{Access, STAGES, shader_source};
use posefuse::bp::types::WG;
use std::mem::{offset_of, size_of};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn module(src: &str) -> naga::Module {
    naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)))
}

fn validate(name: &str, src: &str) -> naga::Module {
    let m = module(src);
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&m)
        .unwrap_or_else(|e| panic!("shaders/{name}.wgsl: {}", e.emit_to_string(src)));
    m
}

#[test]
fn every_shader_is_a_registered_stage_and_validates() {
    let mut files: Vec<String> = std::fs::read_dir(format!("{ROOT}/shaders"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wgsl"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .filter(|n| n != "common")
        .collect();
    files.sort();
    let mut registered: Vec<String> = STAGES.iter().map(|s| s.name.to_string()).collect();
    registered.sort();
    assert_eq!(files, registered, "shaders/ and bp::gpu::STAGES");
    for stage in STAGES {
        let on_disk = std::fs::read_to_string(format!("{ROOT}/shaders/{}.wgsl", stage.name)).unwrap();
        assert_eq!(on_disk, stage.source, "{}: the engine compiles another source", stage.name);
        let m = validate(stage.name, &shader_source(stage.source));
        assert!(m.entry_points.iter().any(|e| e.name == "main"), "shaders/{}.wgsl has no main", stage.name);
        // Every entry point runs WG invocations, the size the host's dispatch counts assume,
        // named, not written as a number: a literal would not follow a change of WG.
        for e in &m.entry_points {
            assert_eq!(e.workgroup_size, [WG, 1, 1], "shaders/{}.wgsl: {}'s workgroup size", stage.name, e.name);
        }
        for (i, _) in on_disk.match_indices("@workgroup_size(") {
            let arg: String = on_disk[i + "@workgroup_size(".len()..].chars().take_while(|&c| c != ')').collect();
            assert_eq!(arg, "WG", "shaders/{}.wgsl: @workgroup_size({arg}) is not the emitted WG", stage.name);
        }
    }
    validate("common", &shader_source(""));
}

/// (binding, name, access) of a module's group-0 resources, in binding order.
fn reflected(m: &naga::Module) -> Vec<(u32, String, Access)> {
    let mut out: Vec<(u32, String, Access)> = m
        .global_variables
        .iter()
        .filter_map(|(_, g)| {
            let b = g.binding.as_ref()?;
            assert_eq!(b.group, 0);
            let access = match g.space {
                naga::AddressSpace::Uniform => Access::Uniform,
                naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => Access::ReadWrite,
                naga::AddressSpace::Storage { .. } => Access::Read,
                other => panic!("{:?}: unexpected address space {other:?}", g.name),
            };
            Some((b.binding, g.name.clone().unwrap(), access))
        })
        .collect();
    out.sort_by_key(|b| b.0);
    out
}

/// The engine binds buffers by the names in each stage's list: a list out of step with its
/// shader (two entries swapped, one missing, read-only where the shader writes) fails here.
#[test]
fn stage_binding_lists_are_the_shaders_own() {
    for stage in STAGES {
        let m = module(&shader_source(stage.source));
        let shader = reflected(&m);
        let listed: Vec<(u32, String, Access)> = stage.bindings.iter().enumerate().map(|(i, b)| (i as u32, b.name.to_string(), b.access)).collect();
        assert_eq!(listed, shader, "{}: binding list vs shaders/{}.wgsl", stage.name, stage.name);
        assert_eq!(stage.bindings[0].access, Access::Uniform, "{}: binding 0 is the dispatch's parameters", stage.name);
    }
}

/// The parameter names of `pub fn <stage>(...)` in `src/bp/cpu/<stage>.rs`.
fn twin_parameters(stage: &str) -> Vec<String> {
    let src = std::fs::read_to_string(format!("{ROOT}/src/bp/cpu/{stage}.rs")).unwrap_or_else(|e| panic!("no CPU twin of {stage}: {e}"));
    let sig = src.split(&format!("\npub fn {stage}(")).nth(1).unwrap_or_else(|| panic!("src/bp/cpu/{stage}.rs has no `pub fn {stage}(`"));
    let args = &sig[..sig.find(')').unwrap()];
    args.split(',').filter_map(|a| a.split(':').next()).map(|n| n.trim().to_string()).filter(|n| !n.is_empty()).collect()
}

/// Each CPU twin takes its shader's bindings in `@binding` order, under the same names; the
/// shaders' scratch buffers (a GPU workgroup's working memory) are the twins' own memory.
#[test]
fn cpu_twins_take_their_shaders_bindings_in_order() {
    for stage in STAGES {
        let shader: Vec<&str> = stage.bindings.iter().map(|b| b.name).filter(|n| !n.ends_with("_scratch")).collect();
        assert_eq!(twin_parameters(stage.name), shader, "src/bp/cpu/{}.rs vs shaders/{}.wgsl", stage.name, stage.name);
    }
}

/// What naga reads from the emitted constants is the Rust value, bit for bit.
#[test]
fn emitted_constants_keep_their_bits() {
    use posefuse::bp::types as t;
    let m = module(&shader_source(""));
    let value = |name: &str| -> naga::Literal {
        let (_, c) = m.constants.iter().find(|(_, c)| c.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no constant {name}"));
        match m.global_expressions[c.init] {
            naga::Expression::Literal(l) => l,
            ref other => panic!("{name}: {other:?}"),
        }
    };
    let f = |name: &str, want: f32| match value(name) {
        naga::Literal::F32(v) => assert_eq!(v.to_bits(), want.to_bits(), "{name}: {v} vs {want}"),
        other => panic!("{name}: {other:?}"),
    };
    let u = |name: &str, want: u32| assert_eq!(value(name), naga::Literal::U32(want), "{name}");
    f("EXP_MIN_ARG", posefuse::fastmath::EXP_MIN_ARG);
    f("EXP2_MIN_ARG", posefuse::fastmath::EXP2_MIN_ARG);
    f("SMALLEST_NORMAL", f32::MIN_POSITIVE);
    f("TRUSTED_SUM", t::TRUSTED_SUM);
    f("TRUSTED", t::TRUSTED);
    f("UNTRUSTED_BOUND", t::UNTRUSTED_BOUND);
    f("MIN_DEPTH", posefuse::model::camera::MIN_DEPTH as f32);
    // The polynomial coefficients, whose bits the shaders once spelled out themselves.
    for (name, bits) in [("LOG2E", 0x3fb8_aa3b), ("LN2_HI", 0x3f31_7200), ("LN2_LO", 0x35bf_be8e), ("E0", 0x3f80_0001), ("E5", 0x3c07_f2de), ("T9", 0x3de3_8e39), ("X5", 0x3aae_046d)] {
        f(name, f32::from_bits(bits));
    }
    u("MAX_M", t::MAX_M as u32);
    u("WG", t::WG);
    u("NO_SLOT", posefuse::crf::NO_SLOT);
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
    use posefuse::model::camera::GpuCamera;
    let common = shader_source("");
    let data = std::fs::read_to_string(format!("{ROOT}/shaders/data_term.wgsl")).unwrap();
    let data = shader_source(&data);
    let limb = shader_source(&std::fs::read_to_string(format!("{ROOT}/shaders/limb.wgsl")).unwrap());
    let cases: Vec<(&str, &str, usize, Vec<usize>)> = vec![
        (&limb, "LimbBone", size_of::<LimbBone>(), vec![
            offset_of!(LimbBone, length), offset_of!(LimbBone, coef), offset_of!(LimbBone, rise_margin), offset_of!(LimbBone, cap), offset_of!(LimbBone, rise),
        ]),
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
    ];
    for (src, name, size, offsets) in cases {
        let (nsize, noffsets) = layout(src, name);
        assert_eq!(nsize as usize, size, "{name}: size");
        assert_eq!(noffsets.iter().map(|&o| o as usize).collect::<Vec<_>>(), offsets, "{name}: offsets");
    }
}
