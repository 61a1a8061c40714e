//! The GPU engine: the same stages as the CPU engine, as WGSL compute kernels through wgpu,
//! batched over all people, joints and frames. Calls record dispatches; they are submitted
//! together when the host needs a result (`finish`, a readback, an upload), so a BP run is a
//! handful of submissions, not one per dispatch.
//!
//! Each stage has one home, `bp/gpu/<stage>.rs`: its shader, its binding list (checked against
//! naga's reflection of the shader in `tests/shaders.rs`), the buffers only it uses, and the
//! function that records its dispatches. This file holds what they share: the buffers by name
//! (a binding's name is its WGSL variable's), the recorder and the submission.

mod argmax;
mod belief;
mod chain;
mod collision;
mod data_term;
pub mod device;
mod limb;
mod temporal;

pub use chain::chain_steps_per_dispatch;

use super::engine::{Engine, Problem};
use super::types::{BpParams, WG};
use crate::crf::{Blocks, CrfParams, Graph, Side};
use crate::error::{Error, Result};
use crate::bp::gpu::device::Gpu;
use std::collections::BTreeMap;
use std::ops::Range;
use wgpu::util::DeviceExt;

const COMMON: &str = include_str!("../../../shaders/common.wgsl");
/// Uniforms of recorded dispatches live in one buffer, one aligned slot each.
const PARAM_SLOT: u64 = 256;

/// How a kernel binds one of its buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// The dispatch's parameters (binding 0 of every kernel), from the uniform arena.
    Uniform,
    Read,
    ReadWrite,
}

/// One binding: the name of its WGSL variable, which is also the engine's name for the buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    pub name: &'static str,
    pub access: Access,
}

pub(crate) const fn uniform(name: &'static str) -> Binding {
    Binding { name, access: Access::Uniform }
}
pub(crate) const fn read(name: &'static str) -> Binding {
    Binding { name, access: Access::Read }
}
pub(crate) const fn read_write(name: &'static str) -> Binding {
    Binding { name, access: Access::ReadWrite }
}

/// A stage: `shaders/<name>.wgsl`, its bindings in `@binding` order.
#[derive(Debug)]
pub struct Stage {
    pub name: &'static str,
    pub source: &'static str,
    pub bindings: &'static [Binding],
}

/// Every stage the engine runs.
pub const STAGES: [&Stage; 7] = [&data_term::STAGE, &temporal::STAGE, &chain::STAGE, &collision::STAGE, &limb::STAGE, &belief::STAGE, &argmax::STAGE];

/// The full source of a stage's shader, as compiled (also what the naga tests validate): the
/// shared constants, `common.wgsl`, then the stage.
pub fn shader_source(stage_source: &str) -> String {
    format!("{}\n{COMMON}\n{stage_source}", super::types::wgsl_constants())
}

/// A compiled stage.
struct Kernel {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
}

impl Kernel {
    fn new(gpu: &Gpu, stage: &Stage) -> Result<Kernel> {
        gpu.scoped(&format!("compiling shaders/{}.wgsl", stage.name), || {
            let module = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(stage.name),
                source: wgpu::ShaderSource::Wgsl(shader_source(stage.source).into()),
            });
            let pipeline = gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(stage.name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            let layout = pipeline.get_bind_group_layout(0);
            Kernel { pipeline, layout }
        })
    }
}

struct Dispatch {
    stage: &'static Stage,
    params: Vec<u8>,
    workgroups: u32,
}

/// Splits of work that stay inside the adapter's limits; tests set them small to force chunking.
#[derive(Clone, Copy, Debug)]
pub struct ChunkLimits {
    /// Workgroups per dispatch dimension.
    pub max_workgroups: u32,
    /// Bytes of heat maps per upload.
    pub max_heat_bytes: u64,
}

pub struct GpuEngine {
    gpu: Gpu,
    kernels: BTreeMap<&'static str, Kernel>,
    limits: ChunkLimits,
    graph: Graph,
    params: CrfParams,
    blocks: Blocks,
    n_cameras: u32,
    /// The problem's buffers, by the name the kernels bind them under.
    buffers: BTreeMap<&'static str, wgpu::Buffer>,
    pending: Vec<Dispatch>,
    /// Floats of chain scratch per workgroup, and blocks per chain dispatch (`chain::prepare`).
    chain_stride: usize,
    chain_per_dispatch: usize,
    /// Factors per temporal dispatch, once its scratch exists (`temporal::record`).
    temporal_per_dispatch: usize,
}

/// A clear error when a buffer of `bytes` would exceed the adapter's binding limit.
fn check_binding(gpu: &Gpu, label: &str, bytes: u64) -> Result<()> {
    let limit = gpu.limits.max_storage_buffer_binding_size;
    if bytes > limit {
        return Err(Error::Gpu(format!(
            "the {label} buffer needs {} MiB but {} binds at most {} MiB per buffer; use a shorter --window, fewer --hypotheses, or --backend cpu",
            bytes >> 20,
            gpu.info.name,
            limit >> 20
        )));
    }
    Ok(())
}

/// A storage buffer holding `bytes` (at least 16: zero-sized bindings are invalid).
fn storage(gpu: &Gpu, label: &str, bytes: &[u8]) -> Result<wgpu::Buffer> {
    check_binding(gpu, label, bytes.len() as u64)?;
    let data: Vec<u8> = if bytes.is_empty() { vec![0; 16] } else { bytes.to_vec() };
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    Ok(gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: &data, usage }))
}

/// A zero-filled storage buffer of `bytes` (at least 16), within the binding limit.
fn zeroed(gpu: &Gpu, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
    check_binding(gpu, label, bytes)?;
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
    Ok(gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: bytes.max(16), usage, mapped_at_creation: false }))
}

impl GpuEngine {
    /// Open the adapter chosen from the environment and compile the kernels.
    pub fn new() -> Result<GpuEngine> {
        let gpu = Gpu::open()?;
        let limits = ChunkLimits {
            max_workgroups: gpu.limits.max_compute_workgroups_per_dimension,
            max_heat_bytes: gpu.limits.max_storage_buffer_binding_size,
        };
        let kernels = STAGES.iter().map(|s| Ok((s.name, Kernel::new(&gpu, s)?))).collect::<Result<_>>()?;
        Ok(GpuEngine {
            gpu,
            kernels,
            limits,
            graph: Graph::default(),
            params: CrfParams::default(),
            blocks: Blocks::default(),
            n_cameras: 0,
            buffers: BTreeMap::new(),
            pending: Vec::new(),
            chain_stride: 0,
            chain_per_dispatch: 0,
            temporal_per_dispatch: 0,
        })
    }

    /// Use smaller chunks than the adapter allows (for tests of the chunking itself).
    pub fn with_limits(mut self, max_workgroups: u32, max_heat_bytes: u64) -> GpuEngine {
        self.limits.max_workgroups = max_workgroups.clamp(1, self.limits.max_workgroups);
        self.limits.max_heat_bytes = max_heat_bytes.clamp(1, self.limits.max_heat_bytes);
        self
    }

    pub fn adapter_name(&self) -> &str {
        &self.gpu.info.name
    }

    /// A software rasteriser's adapter (lavapipe, llvmpipe, WARP): CPU code, for tests.
    pub fn is_software(&self) -> bool {
        self.gpu.info.software
    }

    fn buffer(&self, name: &str) -> Result<&wgpu::Buffer> {
        self.buffers.get(name).ok_or_else(|| Error::Gpu(format!("no {name} buffer: the GPU engine was used before prepare(), or a stage ran before its inputs")))
    }

    /// Add (or replace) the buffer the kernels bind as `name`.
    fn insert(&mut self, name: &'static str, buffer: wgpu::Buffer) {
        self.buffers.insert(name, buffer);
    }

    fn record(&mut self, stage: &'static Stage, params: &[u8], workgroups: u32) {
        if workgroups > 0 {
            self.pending.push(Dispatch { stage, params: params.to_vec(), workgroups });
        }
    }

    /// Record `stage` over `items`, one workgroup per item, in dispatches of at most `step`
    /// items (at most `max_workgroups`: a scratch buffer's regions), each group of items
    /// running its `steps.0` steps (params.step_begin .. step_end) in dispatches of `steps.1`,
    /// the steps of a group before the next group's.
    fn record_per_item(&mut self, stage: &'static Stage, items: Range<usize>, base: BpParams, step: usize, steps: (usize, usize)) {
        let step = step.min(self.limits.max_workgroups as usize).max(1);
        let mut s = items.start;
        while s < items.end {
            let n = step.min(items.end - s);
            for step_begin in (0..steps.0).step_by(steps.1.max(1)) {
                let step_end = (step_begin + steps.1).min(steps.0);
                let p = BpParams { start: s as u32, count: n as u32, step_begin: step_begin as u32, step_end: step_end as u32, ..base };
                self.record(stage, bytemuck::bytes_of(&p), n as u32);
            }
            s += n;
        }
    }

    /// Record `stage` over variables `vars`, one invocation per variable.
    fn record_per_var(&mut self, stage: &'static Stage, vars: Range<usize>, base: BpParams) {
        let step = self.limits.max_workgroups as usize * WG as usize;
        let mut s = vars.start;
        while s < vars.end {
            let n = step.min(vars.end - s);
            let p = BpParams { start: s as u32, count: n as u32, ..base };
            self.record(stage, bytemuck::bytes_of(&p), (n as u32).div_ceil(WG));
            s += n;
        }
    }

    /// The bind group of one dispatch: its uniform slot, then the stage's buffers by name.
    fn bind_group(&self, stage: &Stage, arena: &wgpu::Buffer, slot: u64, size: u64) -> Result<wgpu::BindGroup> {
        let uniform = wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: arena, offset: slot * PARAM_SLOT, size: wgpu::BufferSize::new(size) });
        let mut entries = Vec::with_capacity(stage.bindings.len());
        for (i, b) in stage.bindings.iter().enumerate() {
            let resource = match b.access {
                Access::Uniform => uniform.clone(),
                Access::Read | Access::ReadWrite => self.buffer(b.name)?.as_entire_binding(),
            };
            entries.push(wgpu::BindGroupEntry { binding: i as u32, resource });
        }
        let layout = &self.kernels[stage.name].layout;
        Ok(self.gpu.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(stage.name), layout, entries: &entries }))
    }

    /// Submit every recorded dispatch, in order, in one command buffer.
    fn flush(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let pending = std::mem::take(&mut self.pending);
        let mut arena_bytes = vec![0u8; pending.len() * PARAM_SLOT as usize];
        for (i, d) in pending.iter().enumerate() {
            arena_bytes[i * PARAM_SLOT as usize..][..d.params.len()].copy_from_slice(&d.params);
        }
        self.gpu.scoped("running the BP kernels", || -> Result<()> {
            let arena = self.gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("dispatch params"),
                contents: &arena_bytes,
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let groups: Vec<wgpu::BindGroup> =
                pending.iter().enumerate().map(|(i, d)| self.bind_group(d.stage, &arena, i as u64, d.params.len() as u64)).collect::<Result<_>>()?;
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for (d, g) in pending.iter().zip(&groups) {
                    pass.set_pipeline(&self.kernels[d.stage.name].pipeline);
                    pass.set_bind_group(0, g, &[]);
                    pass.dispatch_workgroups(d.workgroups, 1, 1);
                }
            }
            self.gpu.queue.submit([enc.finish()]);
            Ok(())
        })?
    }

    /// Submit what is recorded, then read `n` values of buffer `name` back, as the type the
    /// buffer holds (f32, or u32 for indices).
    fn read<T: bytemuck::Pod>(&mut self, name: &str, n: usize) -> Result<Vec<T>> {
        self.flush()?;
        let bytes = self.gpu.read(self.buffer(name)?, (n * std::mem::size_of::<T>()) as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    fn read_f32(&mut self, name: &str, n: usize) -> Result<Vec<f32>> {
        self.read(name, n)
    }

    /// Overwrite the start of buffer `name` (after what is recorded runs).
    fn write_f32(&mut self, name: &str, data: &[f32]) -> Result<()> {
        self.flush()?;
        if !data.is_empty() {
            self.gpu.queue.write_buffer(self.buffer(name)?, 0, bytemuck::cast_slice(data));
        }
        Ok(())
    }
}

impl Engine for GpuEngine {
    fn backend(&self) -> String {
        format!("gpu ({}, {}, driver {})", self.gpu.info.name, self.gpu.info.backend, self.gpu.info.driver)
    }

    fn prepare(&mut self, p: &Problem) -> Result<()> {
        self.pending.clear();
        self.buffers.clear();
        let g = p.graph;
        self.graph = g.clone();
        self.params = p.params.clone();
        self.n_cameras = p.cameras.len() as u32;
        let n = g.num_vars * g.m;
        // Outputs start as NaN (argmax as u32::MAX): an element a kernel never wrote cannot pass.
        let nans: Vec<u8> = bytemuck::cast_slice(&vec![f32::NAN; n]).to_vec();
        let gpu = &self.gpu;
        let made = gpu.scoped("allocating GPU buffers", || -> Result<Vec<(&'static str, wgpu::Buffer)>> {
            Ok(vec![
                ("cameras", storage(gpu, "cameras", bytemuck::cast_slice(p.cameras))?),
                ("maps", storage(gpu, "heat-map layout", bytemuck::cast_slice(p.maps))?),
                ("pf_frames", storage(gpu, "person-frame", bytemuck::cast_slice(p.pf_frames))?),
                ("joint_cams", storage(gpu, "joint-camera", bytemuck::cast_slice(p.joint_cams))?),
                ("positions", storage(gpu, "hypothesis", bytemuck::cast_slice(p.positions))?),
                ("unary", storage(gpu, "data-term", &nans)?),
                ("beliefs", storage(gpu, "belief", &nans)?),
                ("messages", storage(gpu, "message", &vec![0u8; g.num_slots() * g.m * 4])?),
                ("temporal_factors", storage(gpu, "temporal-factor", bytemuck::cast_slice(&g.temporal))?),
                ("collision_factors", storage(gpu, "collision-factor", bytemuck::cast_slice(&g.collision))?),
                ("limb_factors", storage(gpu, "limb-factor", bytemuck::cast_slice(&g.limb))?),
                ("limb_bones", storage(gpu, "limb-bone", &vec![0u8; g.limb.len() * size_of::<crate::bp::types::LimbBone>()])?),
                ("incoming", storage(gpu, "incoming-slot", bytemuck::cast_slice(&g.incoming))?),
            ])
        })??;
        for (name, b) in made {
            self.insert(name, b);
        }
        chain::prepare(self, p)?;
        argmax::prepare(self)?;
        Ok(())
    }

    fn data_term(&mut self, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()> {
        data_term::run(self, vars, chunk_first_frame, heat, frame_stride)
    }

    fn set_unary(&mut self, unary: &[f32]) -> Result<()> {
        if unary.len() != self.graph.num_vars * self.graph.m {
            return Err(Error::Config(format!("{} data-term values for {} variable states", unary.len(), self.graph.num_vars * self.graph.m)));
        }
        self.write_f32("unary", unary)
    }

    fn reset_messages(&mut self) -> Result<()> {
        let uniform = vec![-(self.graph.m as f32).ln(); self.graph.num_slots() * self.graph.m];
        self.write_f32("messages", &uniform)?;
        chain::reset(self)
    }

    fn beliefs(&mut self, vars: Range<usize>) -> Result<()> {
        belief::record(self, vars);
        Ok(())
    }

    fn temporal(&mut self, factors: Range<usize>) -> Result<()> {
        temporal::record(self, factors)
    }

    fn collision(&mut self, factors: Range<usize>) -> Result<()> {
        collision::record(self, factors);
        Ok(())
    }

    fn limb(&mut self, factors: Range<usize>) -> Result<()> {
        limb::record(self, factors);
        Ok(())
    }

    fn set_limb_bones(&mut self, bones: &[crate::bp::types::LimbBone]) -> Result<()> {
        limb::set_bones(self, bones)
    }

    fn chain(&mut self, side: Side, parity: u32) -> Result<()> {
        chain::record(self, side, parity);
        Ok(())
    }

    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
        argmax::run(self)
    }

    fn read_beliefs(&mut self) -> Result<Vec<f32>> {
        self.read_f32("beliefs", self.graph.num_vars * self.graph.m)
    }
    fn read_unary(&mut self) -> Result<Vec<f32>> {
        self.read_f32("unary", self.graph.num_vars * self.graph.m)
    }
    fn read_messages(&mut self) -> Result<Vec<f32>> {
        self.read_f32("messages", self.graph.num_slots() * self.graph.m)
    }
    fn finish(&mut self) -> Result<()> {
        self.flush()?;
        self.gpu.wait()
    }
}
