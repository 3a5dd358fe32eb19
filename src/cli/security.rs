//! The signing and trust flags (docs/security.md): `--signing-key` and
//! `--allow-unsigned` for `fly`, `serve`, `sitl` and `demo`; `--target-system`,
//! `--gcs-sysid` and `--setup-signing` for `fly` and `serve`.

use std::path::PathBuf;

use navbridge::bridge::trust::{Trust, DEFAULT_GCS_SYSID};
use navbridge::error::InputError;
use navbridge::link::signing::{parse_allow_unsigned, SigningKey, SigningSetup};

/// MAVLink 2 signing of the link.
#[derive(clap::Args, Debug, Clone)]
pub struct SigningArgs {
    /// Sign every frame and accept only signed ones: a file (mode 0600) of
    /// 32 raw bytes, or a passphrase hashed with SHA-256 as MAVProxy and
    /// QGroundControl do.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// With a key: message ids still accepted unsigned (comma-separated;
    /// empty for none). Default: RADIO_STATUS (109).
    #[arg(long, value_name = "ID,...", default_value = "109")]
    pub allow_unsigned: String,
}

impl SigningArgs {
    /// The signing setup, or `None` without a key.
    pub fn setup(&self) -> Result<Option<SigningSetup>, InputError> {
        let allow = parse_allow_unsigned("--allow-unsigned", &self.allow_unsigned)?;
        let Some(path) = &self.signing_key else {
            return Ok(None);
        };
        let mut s = SigningSetup::new(SigningKey::load("--signing-key", path)?);
        s.allow_unsigned = allow;
        Ok(Some(s))
    }
}

/// Whom `fly` believes.
#[derive(clap::Args, Debug, Clone)]
pub struct TrustArgs {
    #[command(flatten)]
    pub signing: SigningArgs,
    /// Hand the key to the autopilot with SETUP_SIGNING before flying (for
    /// an autopilot that has none yet; needs --signing-key).
    #[arg(long)]
    pub setup_signing: bool,
    /// Follow the autopilot of this system id only (default: the first
    /// autopilot heartbeat heard).
    #[arg(long, value_name = "N")]
    pub target_system: Option<u8>,
    /// Take commands (goal changes) from this ground-station system id
    /// (repeatable); others are denied.
    #[arg(long = "gcs-sysid", value_name = "N", default_values_t = [DEFAULT_GCS_SYSID])]
    pub gcs_sysids: Vec<u8>,
}

impl TrustArgs {
    /// The trust these flags give, checked.
    pub fn trust(&self) -> Result<Trust, InputError> {
        if self.target_system == Some(0) {
            return Err(InputError::invalid(
                "--target-system",
                "0 is the broadcast id, not a vehicle",
            ));
        }
        if self.gcs_sysids.contains(&0) {
            return Err(InputError::invalid(
                "--gcs-sysid",
                "0 is the broadcast id, not a ground station",
            ));
        }
        Ok(Trust {
            signing: self.signing.setup()?,
            target_system: self.target_system,
            gcs_sysids: self.gcs_sysids.clone(),
            setup_signing: self.setup_signing,
        })
    }
}
