//! The device layer: adapter selection (honouring `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`,
//! `WGPU_POWER_PREF`), device creation with the adapter's real limits, error scopes turned into
//! the library's error, device-loss detection, and the one readback helper.

use crate::error::{Error, Result};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// What `posefuse info` prints about an adapter.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    /// A software rasteriser's adapter (lavapipe, llvmpipe, WARP): CPU code.
    pub software: bool,
    pub driver: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_compute_workgroup_storage_size: u32,
    pub max_storage_buffers_per_shader_stage: u32,
}

fn summary(a: &wgpu::Adapter) -> AdapterSummary {
    let (i, l) = (a.get_info(), a.limits());
    AdapterSummary {
        name: i.name,
        backend: format!("{:?}", i.backend),
        device_type: format!("{:?}", i.device_type),
        software: i.device_type == wgpu::DeviceType::Cpu,
        driver: format!("{} {}", i.driver, i.driver_info).trim().to_string(),
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_buffer_size: l.max_buffer_size,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
    }
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu sees, and the index of the one `open` would pick.
pub fn adapters() -> (Vec<AdapterSummary>, Option<usize>) {
    let inst = instance();
    let list = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    let pick = choose(&list).ok();
    (list.iter().map(summary).collect(), pick)
}

fn rank(t: wgpu::DeviceType, low_power: bool) -> u32 {
    use wgpu::DeviceType::*;
    match (t, low_power) {
        (DiscreteGpu, false) | (IntegratedGpu, true) => 0,
        (IntegratedGpu, false) | (DiscreteGpu, true) => 1,
        (VirtualGpu, _) => 2,
        (Cpu, _) => 3,
        (Other, _) => 4,
    }
}

/// The backends `WGPU_BACKEND` names (comma-separated), else the primary ones; a value that
/// names none (wgpu ignores unknown names) is an error naming the variable.
fn env_backends() -> Result<wgpu::Backends> {
    match wgpu::Backends::from_env() {
        Some(b) if b.is_empty() => Err(Error::Config(format!(
            "WGPU_BACKEND={:?} names no wgpu backend: use vulkan, metal, dx12 or gl (comma-separated), or unset it",
            std::env::var("WGPU_BACKEND").unwrap_or_default()
        ))),
        Some(b) => Ok(b),
        None => Ok(wgpu::Backends::PRIMARY),
    }
}

fn choose(list: &[wgpu::Adapter]) -> Result<usize> {
    let backends = env_backends()?;
    let low_power = std::env::var("WGPU_POWER_PREF").is_ok_and(|v| v.eq_ignore_ascii_case("low"));
    let name = std::env::var("WGPU_ADAPTER_NAME").ok().map(|s| s.to_lowercase());
    let candidates: Vec<(usize, &wgpu::Adapter)> = list
        .iter()
        .enumerate()
        .filter(|(_, a)| backends.contains(wgpu::Backends::from(a.get_info().backend)))
        .filter(|(_, a)| name.as_ref().is_none_or(|n| a.get_info().name.to_lowercase().contains(n)))
        .collect();
    if candidates.is_empty() {
        let seen: Vec<String> = list.iter().map(|a| format!("{} ({:?})", a.get_info().name, a.get_info().backend)).collect();
        let why = match &name {
            Some(n) => format!(" matching WGPU_ADAPTER_NAME={n:?} (adapters seen: {})", if seen.is_empty() { "none".into() } else { seen.join(", ") }),
            None => String::new(),
        };
        return Err(Error::NoAdapter(why));
    }
    Ok(candidates.iter().min_by_key(|(i, a)| (rank(a.get_info().device_type, low_power), *i)).unwrap().0)
}

/// An open device with what the engine needs to know about it.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: AdapterSummary,
    pub limits: wgpu::Limits,
    lost: Arc<AtomicBool>,
}

impl Gpu {
    /// Open the adapter chosen from the environment, with its own limits.
    pub fn open() -> Result<Gpu> {
        let inst = instance();
        let list = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let adapter = &list[choose(&list)?];
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor { label: Some("posefuse"), required_limits: limits.clone(), ..Default::default() };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| Error::Gpu(format!("could not open {}: {e}", adapter.get_info().name)))?;
        let lost = Arc::new(AtomicBool::new(false));
        let flag = lost.clone();
        device.set_device_lost_callback(move |_, _| flag.store(true, Ordering::SeqCst));
        // Errors are caught by scopes; an error outside them must not abort the process.
        device.on_uncaptured_error(Arc::new(|e: wgpu::Error| log::error!("uncaptured GPU error: {e}")));
        Ok(Gpu { device, queue, info: summary(adapter), limits, lost })
    }

    /// Run `f` inside validation and out-of-memory error scopes; their errors become `Error::Gpu`.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let (e1, e2) = (pollster::block_on(val.pop()), pollster::block_on(oom.pop()));
        if let Some(e) = e1.or(e2) {
            return Err(Error::Gpu(format!("{what}: {e}")));
        }
        self.check_lost()?;
        Ok(out)
    }

    pub fn check_lost(&self) -> Result<()> {
        if self.lost.load(Ordering::SeqCst) {
            return Err(Error::Gpu(format!("the device {} was lost", self.info.name)));
        }
        Ok(())
    }

    /// Wait for all submitted work.
    pub fn wait(&self) -> Result<()> {
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        self.check_lost()
    }

    /// Copy `size` bytes of `src` back to the host: staging buffer, copy, map, wait, unmap.
    pub fn read(&self, src: &wgpu::Buffer, size: u64) -> Result<Vec<u8>> {
        if size == 0 {
            return Ok(Vec::new());
        }
        // Scoped: a copy that fails validation would otherwise read back zeros.
        let staging = self.scoped("reading back a GPU buffer", || {
            let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut enc = self.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
            self.queue.submit([enc.finish()]);
            staging
        })?;
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv().map_err(|_| Error::Gpu("the readback never completed".into()))??;
        let bytes = staging.slice(..).get_mapped_range().map_err(|e| Error::Gpu(format!("mapping the readback: {e}")))?.to_vec();
        staging.unmap();
        Ok(bytes)
    }
}
