//! The compute backend, always chosen explicitly (CLI flag or node parameter), never by
//! `Device::default()` guessing: with the `wgpu` feature on a GPU-less machine the default
//! picks a software Vulkan adapter that crashes inside the driver (see BURN_NOTES).

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

/// A burn backend this build can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// burn's `flex` CPU backend (rayon + SIMD); always built.
    #[default]
    Flex,
    /// burn's `wgpu` backend on the default adapter; needs the `wgpu` cargo feature.
    Wgpu,
    /// burn's `cuda` backend on GPU 0; needs the `cuda` cargo feature.
    Cuda,
}

/// Why a backend cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BackendError {
    /// The name is not a backend.
    #[error("unknown backend `{0}`: use one of flex, wgpu, cuda")]
    Unknown(String),
    /// The backend exists but this binary was built without it.
    #[error(
        "backend `{0}` is not built into this binary: rebuild with `--features {0}`, or use `flex`"
    )]
    NotBuilt(&'static str),
    /// The backend is built, but its device failed a first computation (no adapter, no driver).
    #[error("backend `{backend}`: the device failed a first computation ({reason}); {hint}")]
    Unavailable {
        /// The backend's name.
        backend: &'static str,
        /// What went wrong, as far as the backend said.
        reason: String,
        /// How to choose another device.
        hint: &'static str,
    },
}

impl Backend {
    /// The backend's name as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        }
    }

    /// The device to run on, checked with one small computation so that a missing GPU is an
    /// error here rather than a panic on the first frame. wgpu takes the first discrete GPU
    /// unless `CUBECL_WGPU_DEFAULT_DEVICE` names another adapter (e.g. `IntegratedGpu(0)`):
    /// its own default falls back to a software rasterizer (llvmpipe) on a machine without one.
    ///
    /// # Errors
    /// [`BackendError::NotBuilt`] when the cargo feature is off, [`BackendError::Unavailable`]
    /// when the device cannot compute.
    pub fn device(self) -> Result<Device, BackendError> {
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => {
                let kind = if std::env::var_os("CUBECL_WGPU_DEFAULT_DEVICE").is_some() {
                    burn::tensor::DeviceKind::DefaultDevice
                } else {
                    burn::tensor::DeviceKind::DiscreteGpu(0)
                };
                probe(
                    self,
                    Device::wgpu(kind),
                    "choose the adapter with CUBECL_WGPU_DEFAULT_DEVICE (e.g. DiscreteGpu(1), \
                     IntegratedGpu(0)), or use `--backend flex`",
                )
            }
            #[cfg(feature = "cuda")]
            Self::Cuda => probe(
                self,
                Device::cuda(0),
                "check the NVIDIA driver, or use `--backend flex`",
            ),
            #[allow(unreachable_patterns)]
            other => Err(BackendError::NotBuilt(other.name())),
        }
    }
}

/// Sums a one-element tensor on `device`: GPU runtimes report a missing adapter or driver by
/// panicking on their device thread, which reaches the caller as a panic here.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn probe(backend: Backend, device: Device, hint: &'static str) -> Result<Device, BackendError> {
    let sum = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        burn::tensor::Tensor::<1>::ones([1], &device)
            .sum()
            .into_scalar::<f32>()
    }));
    let reason = match sum {
        Ok(v) if v == 1.0 => return Ok(device),
        Ok(v) => format!("the sum of one 1.0 came back as {v}"),
        Err(panic) => panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .map(|m| format!("{m}; the runtime's own message is above"))
            .unwrap_or_else(|| "it panicked; the runtime's message is above".into()),
    };
    Err(BackendError::Unavailable {
        backend: backend.name(),
        reason,
        hint,
    })
}

impl FromStr for Backend {
    type Err = BackendError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "flex" | "cpu" => Ok(Self::Flex),
            "wgpu" => Ok(Self::Wgpu),
            "cuda" => Ok(Self::Cuda),
            _ => Err(BackendError::Unknown(s.to_string())),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_unknown_names_say_which_exist() {
        assert_eq!("flex".parse::<Backend>(), Ok(Backend::Flex));
        assert_eq!("CPU".parse::<Backend>(), Ok(Backend::Flex));
        let err = "tpu".parse::<Backend>().unwrap_err().to_string();
        assert!(
            err.contains("tpu") && err.contains("flex, wgpu, cuda"),
            "{err}"
        );
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn a_backend_not_built_names_the_feature() {
        let err = Backend::Wgpu.device().unwrap_err().to_string();
        assert!(err.contains("--features wgpu"), "{err}");
    }
}
