//! The extra passes of test-time augmentation a [`super::Detector`] can run per frame.

use serde::{Deserialize, Serialize};

/// One extra pass of test-time augmentation, run beside the frame as it is and averaged with
/// it before decoding. Both changes are exact, so the lift tables follow them: no resampling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TestView {
    /// Flip the image left to right and use the mirrored calibration
    /// ([`crate::geometry::mirror`]); its head maps are mirrored back.
    pub mirror: bool,
    /// Move the network-input crop window by whole input pixels `(right, down)`; where it
    /// leaves the image the input is black, as the official crop pads.
    pub shift: [i32; 2],
}

impl TestView {
    /// The flipped view.
    pub const FLIP: Self = Self {
        mirror: true,
        shift: [0, 0],
    };
}

impl std::str::FromStr for TestView {
    type Err = String;

    /// `flip`, `shift=DX,DY` or both joined by `+` (`flip+shift=0,-8`).
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let mut view = Self::default();
        for part in text.split('+').map(str::trim) {
            if part == "flip" {
                view.mirror = true;
            } else if let Some(shift) = part.strip_prefix("shift=") {
                let pixels: Vec<i32> = shift
                    .split(',')
                    .map(|n| n.trim().parse::<i32>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| format!("test view {text:?}: shift {shift:?}: {e}"))?;
                let [dx, dy] = pixels[..] else {
                    return Err(format!(
                        "test view {text:?}: shift takes two whole pixel counts, e.g. shift=0,-8"
                    ));
                };
                view.shift = [dx, dy];
            } else {
                return Err(format!(
                    "test view {text:?}: expected `flip`, `shift=DX,DY` or both joined by `+`"
                ));
            }
        }
        Ok(view)
    }
}
