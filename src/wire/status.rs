//! The node's status outputs: `vision_msgs/LabelInfo` and `diagnostic_msgs/DiagnosticArray`.

use super::time::header;
use crate::live::DiagnosticReport;
use crate::msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use crate::msgs::vision_msgs::{LabelInfo, VisionClass};

/// `label_info`: class id = index in `classes`.
pub fn label_info_msg(frame_id: &str, classes: &[String], threshold: f32) -> LabelInfo {
    LabelInfo {
        header: header(0, frame_id),
        class_map: classes
            .iter()
            .enumerate()
            .map(|(i, c)| VisionClass {
                class_id: u16::try_from(i).unwrap_or(u16::MAX),
                class_name: c.clone(),
            })
            .collect(),
        threshold,
    }
}

/// `/diagnostics`: one status per `(name, report)`.
pub fn diagnostics_msg(
    now_ns: i64,
    hardware_id: &str,
    reports: &[(String, DiagnosticReport)],
) -> DiagnosticArray {
    DiagnosticArray {
        header: header(now_ns, ""),
        status: reports
            .iter()
            .map(|(name, r)| DiagnosticStatus {
                level: r.level as u8,
                name: name.clone(),
                message: r.message.clone(),
                hardware_id: hardware_id.to_owned(),
                values: r
                    .values
                    .iter()
                    .map(|(k, v)| KeyValue {
                        key: k.clone(),
                        value: v.clone(),
                    })
                    .collect(),
            })
            .collect(),
    }
}
