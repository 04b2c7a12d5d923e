//! Choosing the burn device at run time: `--device auto|flex|ndarray|wgpu` (and `cuda` in a
//! build with the `cuda` feature).

use burn::prelude::*;
use burn::tensor::wgpu::WgpuBackend;
use burn::tensor::wgpu::wgpu::DeviceType;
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
            Ok((
                device,
                description,
                DeviceType::DiscreteGpu | DeviceType::IntegratedGpu | DeviceType::VirtualGpu,
            )) => SelectedDevice { device, description },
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

/// The GPU `auto` tries first: CUDA where it is built in and answers, else wgpu's adapter.
fn auto_gpu() -> Result<(Device, String, DeviceType), DeviceError> {
    #[cfg(feature = "cuda")]
    match cuda_device() {
        Ok((device, description)) => return Ok((device, description, DeviceType::DiscreteGpu)),
        Err(e) => tracing::debug!(error = %e, "no CUDA GPU; trying wgpu"),
    }
    wgpu_device()
}

/// burn 0.22 deprecates ndarray in favour of flex, but the issue tracker's CI contract names
/// it, so it stays selectable until burn removes it.
#[allow(deprecated)]
pub fn ndarray() -> Device {
    Device::ndarray()
}
