//! Recent `camera_info` messages of one camera, by stamp, so that each frame is run with the
//! intrinsics stamped like it (what `image_transport::CameraSubscriber` pairs exactly).
//!
//! Image and `camera_info` come on separate topics, so either can arrive first and the model
//! can be busy while the next pair comes in. Once a `camera_info` and an image have carried
//! the same stamp, the camera's intrinsics "follow its images": a frame waits for the
//! `camera_info` of its stamp and runs with the newest one at or before it. A camera whose
//! `camera_info` is stamped otherwise (a latched, once-published message) never follows;
//! its newest `camera_info` applies on arrival, as before.

use std::collections::VecDeque;

use crate::msgs::sensor_msgs::CameraInfo;

/// How many `camera_info` messages are kept: more than a slow model lets pile up.
const KEPT: usize = 16;

/// The kept messages and whether their stamps follow the images'.
#[derive(Debug, Default)]
pub struct InfoHistory {
    kept: VecDeque<(i64, CameraInfo)>,
    last_image_ns: Option<i64>,
    follows_images: bool,
}

impl InfoHistory {
    /// Keeps a `camera_info` of stamp `stamp_ns`; returns whether the stamps follow the
    /// images' (then the caller leaves applying it to [`Self::for_frame`]).
    pub fn on_info(&mut self, stamp_ns: i64, info: CameraInfo) -> bool {
        if self.last_image_ns == Some(stamp_ns) {
            self.follows_images = true;
        }
        // Keep stamp order: a late message goes in its place, a repeated stamp replaces.
        let at = self.kept.partition_point(|(s, _)| *s < stamp_ns);
        if self.kept.get(at).is_some_and(|(s, _)| *s == stamp_ns) {
            self.kept[at].1 = info;
        } else {
            self.kept.insert(at, (stamp_ns, info));
        }
        while self.kept.len() > KEPT {
            self.kept.pop_front();
        }
        self.follows_images
    }

    /// Notes an image of stamp `stamp_ns`.
    pub fn on_image(&mut self, stamp_ns: i64) {
        if self.kept.iter().any(|(s, _)| *s == stamp_ns) {
            self.follows_images = true;
        }
        self.last_image_ns = Some(stamp_ns);
    }

    /// Whether `camera_info` stamps follow the images'.
    pub fn follows_images(&self) -> bool {
        self.follows_images
    }

    /// Whether a frame of stamp `stamp_ns` has its `camera_info` (always, when the stamps do
    /// not follow the images').
    pub fn reaches(&self, stamp_ns: i64) -> bool {
        !self.follows_images || self.kept.back().is_some_and(|(s, _)| *s >= stamp_ns)
    }

    /// The `camera_info` to run a frame of stamp `stamp_ns` with, when the stamps follow the
    /// images': the newest at or before it (`None` otherwise, or when all are later).
    pub fn for_frame(&self, stamp_ns: i64) -> Option<&CameraInfo> {
        if !self.follows_images {
            return None;
        }
        let at = self.kept.partition_point(|(s, _)| *s <= stamp_ns);
        at.checked_sub(1).map(|i| &self.kept[i].1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(width: u32) -> CameraInfo {
        CameraInfo {
            width,
            ..CameraInfo::default()
        }
    }

    #[test]
    fn unpaired_stamps_never_follow_and_never_wait() {
        let mut h = InfoHistory::default();
        assert!(!h.on_info(0, info(1)), "a latched camera_info stamped 0");
        h.on_image(100);
        h.on_image(200);
        assert!(!h.follows_images());
        assert!(h.reaches(300));
        assert!(h.for_frame(200).is_none());
    }

    #[test]
    fn paired_stamps_follow_in_either_arrival_order() {
        let mut image_first = InfoHistory::default();
        image_first.on_image(100);
        assert!(image_first.on_info(100, info(1)));

        let mut info_first = InfoHistory::default();
        assert!(!info_first.on_info(100, info(1)));
        info_first.on_image(100);
        assert!(info_first.follows_images());
    }

    #[test]
    fn a_frame_waits_for_its_stamp_and_gets_the_newest_at_or_before_it() {
        let mut h = InfoHistory::default();
        h.on_info(100, info(1));
        h.on_image(100);
        h.on_image(200);
        assert!(!h.reaches(200), "frame 200's camera_info has not come");
        assert_eq!(h.for_frame(200).map(|i| i.width), Some(1));
        h.on_info(300, info(3));
        h.on_info(200, info(2));
        assert!(h.reaches(200));
        assert_eq!(
            h.for_frame(200).map(|i| i.width),
            Some(2),
            "late one in place"
        );
        assert_eq!(h.for_frame(250).map(|i| i.width), Some(2));
        assert_eq!(h.for_frame(300).map(|i| i.width), Some(3));
        assert!(h.for_frame(99).is_none());
        h.on_info(300, info(4));
        assert_eq!(
            h.for_frame(300).map(|i| i.width),
            Some(4),
            "same stamp replaces"
        );
    }

    #[test]
    fn only_the_newest_are_kept() {
        let mut h = InfoHistory::default();
        h.on_image(0);
        for s in 0..40 {
            h.on_info(s * 10, info(s as u32));
        }
        assert!(h.for_frame(5).is_none(), "stamp 0 is gone");
        assert_eq!(h.for_frame(395).map(|i| i.width), Some(39));
    }
}
