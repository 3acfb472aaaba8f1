//! The names of the messages' code fields, as every JSON writer spells them
//! (`layoutctl echo --json`, the recorder's and the live view's status
//! channel, the bridge's status service, the Python client): one spelling in
//! one place. A code no variant has is `"invalid"` (`"unknown"` for the
//! handedness, whose 0 means not yet known).

use crate::{AlignmentState, ConfirmReason, Handedness, LocalizationState};

/// An [`AlignmentState`] code's name.
pub fn state_name(code: u32) -> &'static str {
    match AlignmentState::from_code(code) {
        Some(AlignmentState::Searching) => "searching",
        Some(AlignmentState::Tracking) => "tracking",
        Some(AlignmentState::Realigning) => "realigning",
        Some(AlignmentState::Lost) => "lost",
        Some(AlignmentState::Confirming) => "confirming",
        None => "invalid",
    }
}

/// A [`ConfirmReason`] code's name.
pub fn reason_name(code: u32) -> &'static str {
    match ConfirmReason::from_code(code) {
        Some(ConfirmReason::None) => "none",
        Some(ConfirmReason::TooFewPairs) => "too_few_pairs",
        Some(ConfirmReason::TooFewDistinctTurns) => "too_few_distinct_turns",
        Some(ConfirmReason::HandednessUndecided) => "handedness_undecided",
        Some(ConfirmReason::RotationSigma) => "rotation_sigma",
        Some(ConfirmReason::PositionSigma) => "position_sigma",
        Some(ConfirmReason::HeightSigma) => "height_sigma",
        Some(ConfirmReason::FitChanged) => "fit_changed",
        None => "invalid",
    }
}

/// A [`LocalizationState`] code's name.
pub fn localization_name(code: u32) -> &'static str {
    match LocalizationState::from_code(code) {
        Some(LocalizationState::Session) => "session",
        Some(LocalizationState::Localizing) => "localizing",
        Some(LocalizationState::Localized) => "localized",
        Some(LocalizationState::Ambiguous) => "ambiguous",
        None => "invalid",
    }
}

/// A [`Handedness`] code's name.
pub fn handedness_name(code: u32) -> &'static str {
    match code {
        x if x == Handedness::Upright as u32 => "upright",
        x if x == Handedness::Mirrored as u32 => "mirrored",
        _ => "unknown",
    }
}

/// A map id as 16 hex digits: JSON readers that hold numbers as doubles
/// (JavaScript) would round a 64-bit integer.
pub fn map_id_string(id: u64) -> String {
    format!("{id:016x}")
}

/// The alignment status as JSON, the one object every writer sends (names
/// for codes, null for a number not yet known, the map id as hex).
#[cfg(feature = "json")]
pub fn alignment_json(a: &crate::AlignmentStatus) -> serde_json::Value {
    // serde_json writes a non-finite f64 as null.
    serde_json::json!({
        "topic": "alignment",
        "schema_version": a.schema_version,
        "state": state_name(a.state),
        "keyframe_id": a.keyframe_id,
        "stamp_ns": a.stamp_ns,
        "epoch": a.epoch,
        "keyframes_since_change": a.keyframes_since_change,
        "dropped_keyframes": a.dropped_keyframes,
        "has_hypothesis": a.has_hypothesis != 0,
        "d": a.d,
        "phi": a.phi,
        "o": a.o,
        "r_g": a.r_g,
        "support": a.support,
        "confidence": a.confidence,
        "live_hypotheses": a.live_hypotheses,
        "handedness": handedness_name(a.handedness),
        "stale_lidar": a.stale_sensors & crate::STALE_LIDAR != 0,
        "stale_camera": a.stale_sensors & crate::STALE_CAMERA != 0,
        "reason": reason_name(a.reason),
        "sigma3_rotation": a.sigma3_rotation,
        "sigma3_position": a.sigma3_position,
        "sigma3_height": a.sigma3_height,
        "mono_to_unix_ns": a.mono_to_unix_ns,
        "map_id": map_id_string(a.map_id),
        "localization": localization_name(a.localization),
        "layouts_skipped": a.layouts_skipped,
        "labels_skipped": a.labels_skipped,
    })
}

#[cfg(all(test, feature = "json"))]
mod tests {
    use super::*;

    #[test]
    fn unknown_numbers_are_null_and_codes_are_named() {
        let a = crate::AlignmentStatus {
            state: AlignmentState::Confirming as u32,
            reason: ConfirmReason::HeightSigma as u32,
            sigma3_height: f64::NAN,
            map_id: 0xabc,
            ..Default::default()
        };
        let v = alignment_json(&a);
        assert_eq!(v["state"], "confirming");
        assert_eq!(v["reason"], "height_sigma");
        assert!(v["sigma3_height"].is_null());
        assert_eq!(v["map_id"], "0000000000000abc");
        assert_eq!(state_name(999), "invalid");
    }
}
