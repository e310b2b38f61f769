//! The remote monitor: a vehicle's zenoh topics (published by `ar-bridge`, or by `replay`)
//! folded into a [`state::VehicleView`] and drawn in a terminal by [`view::draw`].
//!
//! - input: zenoh `av/<vehicle>/{scene,verdict,command,actuation,instruction,health}`
//! - output: none. The monitor declares subscribers only: it never publishes, so an
//!   access-control policy that lets monitors subscribe and nothing else is enough for it.
//!
//! [`fleet`] writes the logins remote access needs (one per vehicle), where they are installed.

pub mod fleet;
pub mod state;
pub mod view;

use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, thiserror::Error)]
pub enum SubscriptionError {
    #[error("zenoh config {what}: {detail}")]
    Config { what: String, detail: String },
    #[error("opening the zenoh session: {0}")]
    Open(String),
    #[error("subscribing to {key}: {detail}")]
    Subscribe { key: String, detail: String },
    #[error("zenoh: {0}")]
    Receive(String),
}

fn config_error(what: &str, e: impl std::fmt::Display) -> SubscriptionError {
    SubscriptionError::Config {
        what: what.to_string(),
        detail: e.to_string(),
    }
}

/// The zenoh configuration of an observer (monitor, recorder).
///
/// With a file (e.g. `deploy/zenoh/monitor-remote.json5`: a router over TLS, credentials) the
/// file decides everything and `connect`, if given, replaces its endpoints. Without one: a peer
/// that listens nowhere, does not scout, and connects to `connect` (default the bridge on
/// loopback), retrying for ever in the background, so the vehicle may start after the
/// monitor and restart under it.
pub fn subscription_config(
    connect: Option<&str>,
    file: Option<&Path>,
) -> Result<zenoh::Config, SubscriptionError> {
    let mut config = match file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| config_error(&path.display().to_string(), e))?,
        None => {
            let mut c = zenoh::Config::default();
            for (key, value) in [
                ("mode", "\"peer\""),
                ("listen/endpoints", "[]"),
                ("scouting/multicast/enabled", "false"),
                ("scouting/gossip/enabled", "false"),
                // Give up on nothing: retry every 0.5 s at most, for as long as it takes.
                (
                    "connect/retry",
                    "{period_init_ms: 250, period_max_ms: 500, period_increase_factor: 2}",
                ),
            ] {
                c.insert_json5(key, value)
                    .map_err(|e| config_error(key, e))?;
            }
            if connect.is_none() {
                c.insert_json5("connect/endpoints", "[\"tcp/127.0.0.1:7447\"]")
                    .map_err(|e| config_error("connect/endpoints", e))?;
            }
            c
        }
    };
    if let Some(endpoint) = connect {
        let endpoints =
            serde_json::to_string(&[endpoint]).map_err(|e| config_error("--connect", e))?;
        config
            .insert_json5("connect/endpoints", &endpoints)
            .map_err(|e| config_error("--connect", e))?;
    }
    Ok(config)
}

/// A zenoh subscription to every topic of one vehicle, feeding a [`state::VehicleView`].
pub struct VehicleSubscription {
    _session: zenoh::Session,
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    pub view: state::VehicleView,
}

impl VehicleSubscription {
    pub fn open(config: zenoh::Config, vehicle: &str) -> Result<Self, SubscriptionError> {
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| SubscriptionError::Open(e.to_string()))?;
        let view = state::VehicleView::new(vehicle);
        let key = view.key_expr();
        let subscriber = session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(|e| SubscriptionError::Subscribe {
                key,
                detail: e.to_string(),
            })?;
        Ok(Self {
            _session: session,
            subscriber,
            view,
        })
    }

    /// Takes what has arrived, waiting at most `wait` for the first sample; the number taken.
    /// Refused samples are counted in the view, not returned as errors.
    pub fn pump(&mut self, wait: Duration) -> Result<usize, SubscriptionError> {
        let deadline = Instant::now() + wait;
        let mut taken = 0;
        loop {
            let sample = if taken == 0 {
                let left = deadline.saturating_duration_since(Instant::now());
                self.subscriber
                    .recv_timeout(left)
                    .map_err(|e| SubscriptionError::Receive(e.to_string()))?
            } else {
                self.subscriber
                    .try_recv()
                    .map_err(|e| SubscriptionError::Receive(e.to_string()))?
            };
            let Some(sample) = sample else {
                return Ok(taken);
            };
            let payload = sample.payload().to_bytes();
            // A refusal is kept in the view (count and reason) for the screen to show.
            let _ = self
                .view
                .ingest(sample.key_expr().as_str(), &payload, Instant::now());
            taken += 1;
        }
    }
}
