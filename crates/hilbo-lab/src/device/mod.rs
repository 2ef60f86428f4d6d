//! The device link: from a parameter setting to the real-time target.
//!
//! ```text
//! DeviceCommand --SafetyGuard--> SafeSetting --encode--> packet --UDP--> real-time target
//!  (Assist(x) | ZeroAssistance)   (checked)      (raw 48 B | framed 64 B)
//! ```
//!
//! - [`profile`]: the force profile of Table 4.1 (five knots, PCHIP), sampled
//!   over the gait cycle;
//! - [`defaults`]: the default exosuit parameter space and force limit;
//! - [`guard`]: the safety guard, the last check before the socket;
//! - [`packet`]: the raw and framed wire formats;
//! - [`udp`]: the UDP link and its `udp://HOST:PORT?mode=raw|framed` address;
//! - [`simulated`]: an in-process device that records what it received.
//!
//! Every [`DeviceLink`] owns a [`SafetyGuard`] and runs each command through
//! it inside [`DeviceLink::send`]; the encoders accept only the guard's
//! [`SafeSetting`]. No code path can put an unchecked value on the wire. A
//! refused command returns [`DeviceError::Refused`] naming the parameter and
//! the bound, and sends nothing; the caller raises the alarm and sends
//! [`DeviceCommand::ZeroAssistance`], which the guard always accepts.
//!
//! The byte layouts are documented in `docs/device-protocol.md`.
//!
//! # References
//!
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device Using
//!   an Estimator Stopping Process*, Harvard: Table 4.1, Figure 4.1 (the
//!   optimisation computer sends the profile parameters to the real-time
//!   target over Ethernet).

pub mod defaults;
pub mod guard;
pub mod packet;
pub mod profile;
pub mod simulated;
pub mod udp;

use serde::{Deserialize, Serialize};

pub use defaults::{DEFAULT_MAX_PEAK_FORCE_N, default_space};
pub use guard::{GuardError, SafeSetting, SafetyGuard};
pub use packet::{PacketError, PacketMode};
pub use profile::{ForceProfile, ProfileError, ProfileParams, ProfileSamples};
pub use simulated::SimulatedDevice;
pub use udp::{DeviceUrlError, UdpConfig, UdpLink};

/// What the session asks the device to do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum DeviceCommand {
    /// Apply the force profile of these parameters.
    Assist(ProfileParams),
    /// A profile of zero force (pause, stop, fault).
    ZeroAssistance,
}

impl DeviceCommand {
    /// `Assist` from six values in Table 4.1 order.
    pub fn assist(values: [f64; 6]) -> Self {
        DeviceCommand::Assist(ProfileParams::from_array(values))
    }

    /// The setting the device holds under this command, in Table 4.1
    /// order (`None`: zero assistance).
    pub fn setting(&self) -> Option<Vec<f64>> {
        match self {
            DeviceCommand::Assist(p) => Some(p.to_array().to_vec()),
            DeviceCommand::ZeroAssistance => None,
        }
    }
}

/// Confirmation that a command left through the link.
///
/// UDP gives no delivery receipt: an acknowledgement says the packet was
/// handed to the network (or, for the simulated device, received).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceAck {
    /// Sequence number of the packet (counts every packet the link sent,
    /// from 0; framed packets carry it on the wire).
    pub sequence: u32,
    /// The setting as sent.
    pub setting: SafeSetting,
    /// Bytes sent.
    pub bytes: usize,
}

/// Why a command did not reach the device.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DeviceError {
    /// The safety guard refused the command; nothing was sent.
    #[error("safety guard refused the setting: {0}")]
    Refused(#[from] GuardError),
    /// The device address could not be resolved or bound.
    #[error("cannot open the device link to {target}: {source}")]
    Open {
        /// The device address.
        target: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Sending failed (unreachable, refused by the peer, timeout).
    #[error("sending to the device at {target} failed: {source}")]
    Send {
        /// The device address.
        target: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Fewer bytes went out than the packet holds.
    #[error("short send to {target}: {sent} of {expected} bytes")]
    ShortSend {
        /// The device address.
        target: String,
        /// Bytes sent.
        sent: usize,
        /// Packet length.
        expected: usize,
    },
    /// The simulated device is switched to unreachable.
    #[error("the simulated device is unreachable")]
    Unreachable,
}

/// A link to an assistive device (STYLE.md item 1: one required method).
///
/// Implementations run every command through their [`SafetyGuard`] before
/// anything is sent.
pub trait DeviceLink {
    /// Send `command` to the device.
    ///
    /// # Errors
    /// [`DeviceError::Refused`] when the guard refuses (nothing is sent), or a
    /// transport error.
    fn send(&mut self, command: &DeviceCommand) -> Result<DeviceAck, DeviceError>;
}

impl<L: DeviceLink + ?Sized> DeviceLink for Box<L> {
    fn send(&mut self, command: &DeviceCommand) -> Result<DeviceAck, DeviceError> {
        (**self).send(command)
    }
}

/// Where the device is: parsed from `--device`.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
pub enum DeviceTarget {
    /// The in-process simulated device (`sim`, the default).
    #[default]
    Simulated,
    /// A real-time target over UDP (`udp://HOST:PORT?mode=raw|framed`).
    Udp(UdpConfig),
}

impl DeviceTarget {
    /// Parse `sim` or a `udp://` address.
    ///
    /// # Errors
    /// [`DeviceUrlError`] for anything else, or a malformed `udp://` address.
    pub fn parse(text: &str) -> Result<Self, DeviceUrlError> {
        if text.trim() == "sim" {
            Ok(DeviceTarget::Simulated)
        } else {
            UdpConfig::parse(text).map(DeviceTarget::Udp)
        }
    }

    /// Open the link, guarded by `guard`.
    ///
    /// # Errors
    /// [`DeviceError::Open`] if the UDP address cannot be resolved or bound.
    pub fn open(&self, guard: SafetyGuard) -> Result<Box<dyn DeviceLink + Send>, DeviceError> {
        Ok(match self {
            DeviceTarget::Simulated => Box::new(SimulatedDevice::new(guard)),
            DeviceTarget::Udp(config) => Box::new(UdpLink::connect(config, guard)?),
        })
    }
}
