//! Decimal rounding of everything written to JSON.
//!
//! `serde_json` (without its `float_roundtrip` feature) parses numbers of more than ~15 significant
//! digits approximately, so a full-precision `f64` may come back one ulp off. A value rounded to a
//! few decimals prints as that short decimal and parses back exactly (one correctly rounded
//! multiply or divide by an exact power of ten). The generator rounds the camera and the boxes
//! *before* rendering, so the files describe exactly what was drawn.

/// `x` rounded to `dp` decimals (`dp` ≤ 15; `|x|·10^dp` must stay below 2^53).
pub fn round_dp(x: f64, dp: i32) -> f64 {
    let s = 10f64.powi(dp);
    (x * s).round() / s
}

/// Decimals kept for metres, radians and pixels in labels and intrinsics.
pub const LABEL_DP: i32 = 6;

/// Decimals kept for rotation entries and translations of the extrinsic.
pub const EXTRINSIC_DP: i32 = 12;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn rounded_values_round_trip_through_serde_json() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut full_precision_fails = 0;
        for _ in 0..20_000 {
            let x: f64 = rng.random_range(-200.0..200.0);
            for (v, dp) in [(x, LABEL_DP), (x / 300.0, EXTRINSIC_DP)] {
                let r = round_dp(v, dp);
                assert!((r - v).abs() <= 0.501 * 10f64.powi(-dp));
                let back: f64 = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
                assert_eq!(back.to_bits(), r.to_bits(), "{r}");
                let raw: f64 = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
                full_precision_fails += usize::from(raw.to_bits() != v.to_bits());
            }
        }
        // Documents why the rounding exists; if serde_json ever parses exactly this is just 0.
        println!("full-precision values that did not round-trip: {full_precision_fails}");
    }
}
