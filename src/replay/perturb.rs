//! The robustness protocol's per-frame perturbations (the paper's "disturb" table; not in the
//! official code, spec §4.6): a fixed roll/pitch offset (`--perturb roll=1,pitch=1`, degrees)
//! or per-frame normal noise (`--perturb-noise sigma=1.67 --seed S`). Each frame's image is
//! warped by `K·R·K⁻¹` and its extrinsics rotated by the same `R`
//! ([`crate::geometry::perturb`]), so image and calibration stay consistent.
//!
//! The noise of frame `i` depends only on the seed and `i` (its own generator), so it does
//! not change with the order or subset of frames processed.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::geometry::perturb::Perturbation;

/// How each frame is perturbed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum PerturbSpec {
    /// Clean: no perturbation.
    #[default]
    None,
    /// The same offset on every frame.
    Fixed(Perturbation),
    /// Roll ~ N(0, roll_sigma), pitch ~ N(0, pitch_sigma) per frame, degrees.
    Noise {
        /// Roll standard deviation, degrees.
        roll_sigma_deg: f64,
        /// Pitch standard deviation, degrees.
        pitch_sigma_deg: f64,
        /// Base seed.
        seed: u64,
    },
}

/// Parses `key=value,key=value` with the allowed `keys`; every value a finite number.
fn parse_pairs(text: &str, keys: &[&str], flag: &str) -> Result<Vec<(String, f64)>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part
            .split_once('=')
            .ok_or_else(|| format!("{flag}: `{part}` is not key=value (e.g. {}=1)", keys[0]))?;
        let k = k.trim().to_ascii_lowercase();
        if !keys.contains(&k.as_str()) {
            return Err(format!(
                "{flag}: unknown key `{k}` (expected {})",
                keys.join(", ")
            ));
        }
        let v: f64 = v
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| format!("{flag}: {k}={v} is not a finite number"))?;
        if out.iter().any(|(o, _)| *o == k) {
            return Err(format!("{flag}: {k} given twice"));
        }
        out.push((k, v));
    }
    if out.is_empty() {
        return Err(format!("{flag}: empty (e.g. {}=1)", keys[0]));
    }
    Ok(out)
}

impl PerturbSpec {
    /// Parses `--perturb roll=R,pitch=P[,yaw=Y]` (degrees; missing keys are 0).
    ///
    /// # Errors
    /// A message naming the bad part.
    pub fn parse_fixed(text: &str) -> Result<Self, String> {
        let mut p = Perturbation::default();
        for (k, v) in parse_pairs(text, &["roll", "pitch", "yaw"], "--perturb")? {
            match k.as_str() {
                "roll" => p.roll_deg = v,
                "pitch" => p.pitch_deg = v,
                _ => p.yaw_deg = v,
            }
        }
        Ok(Self::Fixed(p))
    }

    /// Parses `--perturb-noise sigma=S` (both axes) or `roll=SR,pitch=SP` (degrees, ≥ 0).
    ///
    /// # Errors
    /// A message naming the bad part.
    pub fn parse_noise(text: &str, seed: u64) -> Result<Self, String> {
        let (mut roll, mut pitch) = (0.0, 0.0);
        for (k, v) in parse_pairs(text, &["sigma", "roll", "pitch"], "--perturb-noise")? {
            if v < 0.0 {
                return Err(format!("--perturb-noise: {k}={v} must be ≥ 0"));
            }
            match k.as_str() {
                "sigma" => (roll, pitch) = (v, v),
                "roll" => roll = v,
                _ => pitch = v,
            }
        }
        Ok(Self::Noise {
            roll_sigma_deg: roll,
            pitch_sigma_deg: pitch,
            seed,
        })
    }

    /// True when frames are left as recorded.
    pub fn is_clean(&self) -> bool {
        matches!(self, Self::None)
    }

    /// The perturbation of frame `index`.
    pub fn for_frame(&self, index: u64) -> Perturbation {
        match *self {
            Self::None => Perturbation::default(),
            Self::Fixed(p) => p,
            Self::Noise {
                roll_sigma_deg,
                pitch_sigma_deg,
                seed,
            } => {
                let mut rng = StdRng::seed_from_u64(splitmix64(seed ^ splitmix64(index)));
                let draw = |sigma: f64, rng: &mut StdRng| {
                    Normal::new(0.0, sigma).map_or(0.0, |n| n.sample(rng))
                };
                let roll_deg = draw(roll_sigma_deg, &mut rng);
                let pitch_deg = draw(pitch_sigma_deg, &mut rng);
                Perturbation {
                    roll_deg,
                    pitch_deg,
                    yaw_deg: 0.0,
                }
            }
        }
    }

    /// A one-line description (`clean`, `fixed roll=1 pitch=1 yaw=0 deg`, `noise …`).
    pub fn describe(&self) -> String {
        match self {
            Self::None => "clean".into(),
            Self::Fixed(p) => format!(
                "fixed roll={} pitch={} yaw={} deg",
                p.roll_deg, p.pitch_deg, p.yaw_deg
            ),
            Self::Noise {
                roll_sigma_deg,
                pitch_sigma_deg,
                seed,
            } => format!(
                "noise roll~N(0,{roll_sigma_deg}) pitch~N(0,{pitch_sigma_deg}) deg seed={seed}"
            ),
        }
    }
}

/// SplitMix64 finaliser: decorrelates nearby seeds and indices.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_offsets_parse() {
        let PerturbSpec::Fixed(p) = PerturbSpec::parse_fixed("roll=1, pitch=-0.5").unwrap() else {
            panic!("fixed")
        };
        assert_eq!((p.roll_deg, p.pitch_deg, p.yaw_deg), (1.0, -0.5, 0.0));
        for bad in ["", "roll", "tilt=1", "roll=x", "roll=1,roll=2", "pitch=inf"] {
            let e = PerturbSpec::parse_fixed(bad).unwrap_err();
            assert!(e.starts_with("--perturb"), "{bad}: {e}");
        }
    }

    #[test]
    fn noise_is_per_frame_seeded_and_has_the_asked_spread() {
        let spec = PerturbSpec::parse_noise("sigma=1.67", 7).unwrap();
        assert_eq!(spec.for_frame(3), spec.for_frame(3));
        assert_ne!(spec.for_frame(3), spec.for_frame(4));
        let other = PerturbSpec::parse_noise("sigma=1.67", 8).unwrap();
        assert_ne!(spec.for_frame(3), other.for_frame(3));
        let n = 4000;
        let (mut s_r, mut s_p, mut m_r) = (0.0, 0.0, 0.0);
        for i in 0..n {
            let p = spec.for_frame(i);
            s_r += p.roll_deg * p.roll_deg;
            s_p += p.pitch_deg * p.pitch_deg;
            m_r += p.roll_deg;
            assert_eq!(p.yaw_deg, 0.0);
        }
        let (sd_r, sd_p) = ((s_r / n as f64).sqrt(), (s_p / n as f64).sqrt());
        // 4000 samples: the sample sd is within ~3 % of σ with overwhelming probability.
        assert!(
            (sd_r - 1.67).abs() < 0.1 && (sd_p - 1.67).abs() < 0.1,
            "{sd_r} {sd_p}"
        );
        assert!((m_r / n as f64).abs() < 0.1);
        let PerturbSpec::Noise {
            roll_sigma_deg,
            pitch_sigma_deg,
            ..
        } = PerturbSpec::parse_noise("roll=2,pitch=0.67", 0).unwrap()
        else {
            panic!("noise")
        };
        assert_eq!((roll_sigma_deg, pitch_sigma_deg), (2.0, 0.67));
        assert!(PerturbSpec::parse_noise("sigma=-1", 0).is_err());
        assert_eq!(PerturbSpec::None.for_frame(9), Perturbation::default());
    }
}
