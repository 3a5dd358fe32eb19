//! Whom the bridge believes (docs/security.md): the signing setup of its
//! link, the one autopilot it follows, and the ground stations whose
//! commands it obeys.

use crate::link::signing::SigningSetup;

/// The system id ground stations use by default (QGroundControl, MAVProxy).
pub const DEFAULT_GCS_SYSID: u8 = 255;

/// Whom `fly` believes.
#[derive(Debug, Clone)]
pub struct Trust {
    /// Sign every frame and accept only signed ones (`--signing-key`).
    pub signing: Option<SigningSetup>,
    /// Follow this autopilot's system id only (`--target-system`); `None`:
    /// the first autopilot heartbeat heard.
    pub target_system: Option<u8>,
    /// Commands (goal changes) are taken from these system ids only
    /// (`--gcs-sysid`); others are acked DENIED.
    pub gcs_sysids: Vec<u8>,
    /// Hand our key to the autopilot with SETUP_SIGNING before flying
    /// (`--setup-signing`).
    pub setup_signing: bool,
}

impl Default for Trust {
    fn default() -> Self {
        Trust {
            signing: None,
            target_system: None,
            gcs_sysids: vec![DEFAULT_GCS_SYSID],
            setup_signing: false,
        }
    }
}

impl Trust {
    /// Whether commands from system `sysid` are obeyed.
    pub fn obeys(&self, sysid: u8) -> bool {
        self.gcs_sysids.contains(&sysid)
    }
}
