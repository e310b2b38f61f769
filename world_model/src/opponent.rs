//! Which human the AV is interacting with when several are about.

use ipc_schema::{ConflictKind, SceneFrame, SchemaError};

/// Below this |delta TTCP| an HV is the opponent whatever the others do (the reference's rule).
pub const CRITICAL_DELTA_TTCP_S: f64 = 4.0;

/// The AV's opponent in a scene: among the HVs with a conflict not yet passed, any with
/// |delta TTCP| below [`CRITICAL_DELTA_TTCP_S`] first, and the smallest |delta TTCP| among
/// those (or among all, when none is critical).
pub fn select_opponent(scene: &SceneFrame) -> Result<Option<usize>, SchemaError> {
    let conflicts = scene.conflicts()?;
    let mut best: Option<(usize, f64)> = None;
    for (i, c) in conflicts.iter().enumerate() {
        if c.kind()? == ConflictKind::None
            || c.ego_distance_to_conflict_m < 0.0 && c.other_distance_to_conflict_m < 0.0
        {
            continue;
        }
        let d = c.delta_ttcp_s.abs();
        if !d.is_finite() {
            continue;
        }
        if best.is_none_or(|(_, b)| d < b) {
            best = Some((i, d));
        }
    }
    // With a strict minimum the "critical" override is implied: a critical HV has the smallest
    // |delta TTCP| of all. It is kept as a named constant for the Actor's status reports.
    Ok(best.map(|(i, _)| i))
}

/// The AV's opponent in `scene` (the human of highest risk): its index among the others and
/// its vehicle id.
pub fn opponent_of(scene: &SceneFrame) -> Option<(usize, u32)> {
    let index = select_opponent(scene).ok().flatten()?;
    let id = scene.others().ok()?.get(index)?.vehicle_id;
    Some((index, id))
}
