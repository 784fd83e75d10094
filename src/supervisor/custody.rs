//! Who has the MAV: updated at each physical change, recorded with each.

use std::fmt;

use serde::Serialize;

/// The MAV's custody.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Custody {
    /// On its dock on the carrier.
    Docked,
    /// Held closed in the gripper.
    Gripped,
    /// The gripper has opened around it; not yet confirmed flying clear.
    Released,
    /// Flying on its own, confirmed by its telemetry.
    Airborne,
    /// On the ground after a flight (motors stopped), wherever it came down.
    Landed,
}

impl Custody {
    pub const ALL: [Custody; 5] = [
        Custody::Docked,
        Custody::Gripped,
        Custody::Released,
        Custody::Airborne,
        Custody::Landed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Custody::Docked => "docked",
            Custody::Gripped => "gripped",
            Custody::Released => "released",
            Custody::Airborne => "airborne",
            Custody::Landed => "landed",
        }
    }

    /// Whether the carrier may move this custody's next physical change:
    /// the legal custody changes, as the flowchart makes them.
    pub fn may_become(self, next: Custody) -> bool {
        use Custody::*;
        matches!(
            (self, next),
            (Docked, Gripped)
                | (Gripped, Docked)
                | (Gripped, Released)
                | (Released, Airborne)
                | (Released, Landed)
                | (Airborne, Landed)
        )
    }
}

impl fmt::Display for Custody {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
