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

    /// The device to run on.
    ///
    /// # Errors
    /// [`BackendError::NotBuilt`] when the cargo feature is off.
    pub fn device(self) -> Result<Device, BackendError> {
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "cuda")]
            Self::Cuda => Ok(Device::cuda(0)),
            #[allow(unreachable_patterns)]
            other => Err(BackendError::NotBuilt(other.name())),
        }
    }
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
