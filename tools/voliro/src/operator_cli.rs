//! The operator's flight commands on a running stack: `voliro arm`, `takeoff`, `hold`, `land`,
//! `disarm` and `kill`. Each goes to the commander through the one path the ground station's
//! commands take (`voliro_runtime::operator`), and exits 0 only on the commander's Accepted;
//! a refusal exits non-zero with the commander's reason (a refused arm names the failing
//! pre-arm check), and so does silence.

use std::time::Duration;

use anyhow::bail;
use voliro_interfaces::GcsCommandKind;
use voliro_runtime::operator::{OperatorAnswer, OperatorClient};
use voliro_runtime::prelude::*;

/// Which stack a command goes to.
#[derive(Debug, Clone, clap::Args)]
pub struct OperatorTarget {
    #[arg(long, default_value = "default")]
    pub namespace: String,
    /// The config directory the stack runs with (default: ./config, else the checkout's).
    #[arg(long)]
    pub config_dir: Option<std::path::PathBuf>,
    /// Longest wait for the commander's answer, s.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
}

/// Sends one command and reports the answer: Ok with what was done, or the refusal as the
/// error.
pub fn send(
    bus: &Bus,
    kind: GcsCommandKind,
    altitude_m: f64,
    force: bool,
    timeout_s: f64,
) -> anyhow::Result<String> {
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        bail!("--timeout-s {timeout_s}: must be a positive number of seconds");
    }
    if kind == GcsCommandKind::Kill && force {
        tracing::error!(
            namespace = bus.namespace(),
            "EMERGENCY STOP requested with --force: the rotors stop, in the air too"
        );
    }
    let mut client = OperatorClient::new(bus)?;
    match client.command(
        kind,
        altitude_m,
        force,
        Duration::from_secs_f64(timeout_s),
    )? {
        OperatorAnswer::Accepted { reason } => {
            tracing::info!(?kind, %reason, "accepted");
            Ok(reason)
        }
        OperatorAnswer::Denied { reason } => bail!("{reason}"),
        OperatorAnswer::Silent => bail!(
            "no answer from a commander in namespace {:?} within {timeout_s} s: is the stack running?",
            bus.namespace()
        ),
    }
}
