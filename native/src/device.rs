//! Choosing the burn device at run time: `--device auto|flex|ndarray|wgpu` (and `cuda` in a
//! build with the `cuda` feature).

use burn::prelude::*;
use burn::tensor::wgpu::WgpuBackend;
use burn::tensor::wgpu::wgpu::{self, AdapterInfo, DeviceType};
use clap::ValueEnum;

/// Where the networks run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum DeviceChoice {
    /// A GPU when wgpu finds a hardware one, else flex (the faster CPU backend here; see
    /// BENCHMARKS.md).
    #[default]
    Auto,
    /// burn's pure-Rust CPU backend, multi-threaded with SIMD.
    Flex,
    /// burn's ndarray CPU backend (deprecated by burn 0.22; CI's test backend).
    Ndarray,
    /// The GPU through wgpu (Vulkan, Metal or DX12). Also runs on a software Vulkan driver
    /// such as Mesa's lavapipe, slowly.
    Wgpu,
    /// An NVIDIA GPU through CUDA (burn's CUDA backend; this build has the `cuda` feature).
    #[cfg(feature = "cuda")]
    Cuda,
}

/// Why no device could be had.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error(
        "wgpu found no usable adapter: {0}. On Debian, Mesa's software Vulkan driver \
         (mesa-vulkan-drivers) gives a CPU adapter; a GPU needs its vendor's Vulkan driver"
    )]
    Wgpu(String),
    #[error("CUDA found no usable GPU: {0}. It needs an NVIDIA GPU and its driver (nvidia-smi lists them)")]
    Cuda(String),
}

/// A ready device and what it is, in words, for the log.
#[derive(Debug, Clone)]
pub struct SelectedDevice {
    pub device: Device,
    pub description: String,
}

/// The platform's native compute API. wgpu's automatic choice also probes OpenGL, whose
/// failure on a machine without a display fills the log with EGL errors, and CubeCL's
/// kernels need a compute API anyway.
fn native_api() -> WgpuBackend {
    if cfg!(target_os = "macos") {
        WgpuBackend::Metal
    } else if cfg!(target_os = "windows") {
        WgpuBackend::Dx12
    } else {
        WgpuBackend::Vulkan
    }
}

/// The wgpu adapter, if any, with its kind.
fn wgpu_device() -> Result<(Device, String, DeviceType), DeviceError> {
    let (device, setup) = Device::wgpu_options()
        .graphics_api(native_api())
        .init_with_setup()
        .map_err(|e| DeviceError::Wgpu(e.to_string()))?;
    let info = setup.adapter.get_info();
    let description = format!("wgpu: {} ({:?}, {:?})", info.name, info.device_type, info.backend);
    Ok((device, description, info.device_type))
}

/// The first CUDA GPU, if one answers: a tensor is made and read back, since burn's CUDA
/// client panics on first use where there is no driver.
#[cfg(feature = "cuda")]
fn cuda_device() -> Result<(Device, String), DeviceError> {
    let attempt = std::panic::catch_unwind(|| {
        let device = Device::cuda(0);
        Tensor::<1>::zeros([1], &device).into_data();
        device
    });
    match attempt {
        Ok(device) => Ok((device, "cuda: GPU 0".to_owned())),
        Err(panic) => {
            let reason = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                .unwrap_or_else(|| "the CUDA client failed to start".to_owned());
            Err(DeviceError::Cuda(reason))
        }
    }
}

/// Make the device `choice` asks for. `auto` takes CUDA first where it is built in, then a
/// hardware GPU through wgpu, and never settles on a software adapter: a CPU backend beats a
/// CPU emulating a GPU.
pub fn select(choice: DeviceChoice) -> Result<SelectedDevice, DeviceError> {
    let flex = || SelectedDevice {
        device: Device::flex(),
        description: "flex (CPU)".to_owned(),
    };
    Ok(match choice {
        DeviceChoice::Flex => flex(),
        DeviceChoice::Ndarray => SelectedDevice {
            device: ndarray(),
            description: "ndarray (CPU)".to_owned(),
        },
        DeviceChoice::Wgpu => {
            let (device, description, _) = wgpu_device()?;
            SelectedDevice { device, description }
        }
        #[cfg(feature = "cuda")]
        DeviceChoice::Cuda => {
            let (device, description) = cuda_device()?;
            SelectedDevice { device, description }
        }
        DeviceChoice::Auto => match auto_gpu() {
            Ok((device, description, kind)) if is_hardware(kind) => SelectedDevice { device, description },
            Ok((_, description, _)) => {
                tracing::debug!(%description, "not a hardware GPU; using the CPU");
                flex()
            }
            Err(e) => {
                tracing::debug!(error = %e, "no GPU; using the CPU");
                flex()
            }
        },
    })
}

/// The GPU `auto` tries first: CUDA where it is built in and answers, else wgpu's adapter
/// where the platform's compute API lists a hardware one.
fn auto_gpu() -> Result<(Device, String, DeviceType), DeviceError> {
    #[cfg(feature = "cuda")]
    match cuda_device() {
        Ok((device, description)) => return Ok((device, description, DeviceType::DiscreteGpu)),
        Err(e) => tracing::debug!(error = %e, "no CUDA GPU; trying wgpu"),
    }
    let adapters = native_adapters();
    if !adapters.iter().any(|a| is_hardware(a.device_type)) {
        let found: Vec<String> = adapters
            .iter()
            .map(|a| format!("{} ({:?})", a.name, a.device_type))
            .collect();
        return Err(DeviceError::Wgpu(if found.is_empty() {
            "no adapter".to_owned()
        } else {
            format!("no hardware adapter, only {}", found.join(", "))
        }));
    }
    wgpu_device()
}

/// A GPU of its own, not a software rasterizer: a CPU emulating a GPU loses to flex.
fn is_hardware(kind: DeviceType) -> bool {
    matches!(
        kind,
        DeviceType::DiscreteGpu | DeviceType::IntegratedGpu | DeviceType::VirtualGpu
    )
}

/// The adapters the platform's compute API lists, asked without making a device. Once made,
/// a burn wgpu device lives as long as the process, with its server thread (which wakes to
/// poll while idle) and, for a software adapter, the driver's worker threads: on a machine
/// without a GPU `auto` would leave them running beside the CPU backend it then picks, which
/// cost the main job about 5 % of the two cores (the thread's own processor time,
/// BENCHMARKS.md, "Side by side").
fn native_adapters() -> Vec<AdapterInfo> {
    let backends = match native_api() {
        WgpuBackend::Metal => wgpu::Backends::METAL,
        WgpuBackend::Dx12 => wgpu::Backends::DX12,
        _ => wgpu::Backends::VULKAN,
    };
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    futures::executor::block_on(instance.enumerate_adapters(backends))
        .iter()
        .map(wgpu::Adapter::get_info)
        .collect()
}

/// burn 0.22 deprecates ndarray in favour of flex, but the issue tracker's CI contract names
/// it, so it stays selectable until burn removes it.
#[allow(deprecated)]
pub fn ndarray() -> Device {
    Device::ndarray()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This process's threads that serve a device: cubecl names them `DSU-…` and `DSD-…`.
    fn device_server_threads() -> Vec<String> {
        std::fs::read_dir("/proc/self/task")
            .map(|tasks| {
                tasks
                    .flatten()
                    .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
                    .map(|name| name.trim().to_owned())
                    .filter(|name| name.starts_with("DSU-") || name.starts_with("DSD-"))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// `auto` on a machine whose compute API offers no hardware adapter (here: none, or
    /// Mesa's lavapipe, which the setup installs) settles on flex and leaves no wgpu device
    /// behind it; before, it made one on the software adapter to read its kind, and that
    /// device's server thread polled for the rest of the run. Where a GPU is listed, `auto`
    /// takes it.
    #[test]
    #[cfg(target_os = "linux")]
    fn auto_without_a_hardware_gpu_runs_on_flex_and_starts_no_device_server() {
        let selected = select(DeviceChoice::Auto).expect("auto always has a device");
        if native_adapters().iter().any(|a| is_hardware(a.device_type)) {
            assert!(
                selected.description.starts_with("wgpu"),
                "{}",
                selected.description
            );
            return;
        }
        assert_eq!(selected.description, "flex (CPU)");
        let sum = Tensor::<1>::ones([4], &selected.device)
            .sum()
            .into_scalar::<f32>();
        assert_eq!(sum, 4.0);
        assert_eq!(device_server_threads(), Vec::<String>::new());
    }
}
