//! The Foxglove live view: a WebSocket server (the `foxglove` SDK's, protocol `foxglove.sdk.v1`) that serves
//! the MCAP log's channels under the same topics and schemas ([`crate::record::channels`]), so that one
//! Foxglove layout (`config/foxglove/radarmap_layout.json`) shows the live robot and its logs.
//!
//! | topic | schema | what goes out live |
//! |---|---|---|
//! | `/map` | `foxglove.Grid` | the map, at most [`LiveConfig::map_rate_hz`] (2 Hz); the newest again to a new subscriber |
//! | `/pose`, `/pose/state`, `/tf` | `foxglove.PoseInFrame`, `radarmap.PoseState`, `foxglove.FrameTransform` | every EKF pose; `base_link`→`radar` every second |
//! | `/radar/points` | `foxglove.PointCloud` | every frame's detections |
//! | `/radar/ego_velocity` | `radarmap.EgoVelocity` | every frame's estimate |
//! | `/diagnostics` | `radarmap.Diagnostics` | every STATUS interval |
//! | `/log` | `foxglove.Log` | every log line |
//!
//! The raw inputs (`/radar/raw`, `/imu/raw`, `/radar/cli`), `/control` and `/radarmap/config` stay in the
//! log only. Message bytes are made by the same encoder as the log's ([`channels::encode_event`]).
//!
//! [`LiveServer`] is not tied to the pipeline: any process can start one and call
//! [`LiveServer::publish_map`], [`LiveServer::publish_pose`], [`LiveServer::publish_event`]. Every method takes
//! `&self`, never blocks on a client, and is cheap when no client is connected (nothing is encoded). The
//! server runs on its own one-thread tokio runtime. A slow client loses its oldest messages in its own
//! bounded queue ([`LiveConfig::client_backlog`], the SDK's `message_backlog_size`); the daemon's pipeline
//! feeds the server through another bounded queue whose drops are counted (`drops.live` in `/diagnostics`).
//!
//! ```no_run
//! use radarmap::foxglove_live::{LiveConfig, LiveServer};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let server = LiveServer::start(&LiveConfig { port: 0, ..LiveConfig::default() })?;
//! println!("open ws://127.0.0.1:{} in Foxglove", server.port());
//! let map = ogm::OccupancyArray { width: 2, height: 1, resolution_m: 0.05, origin_x_m: 0.0,
//!                                 origin_y_m: 0.0, data: vec![-1, 100] };
//! server.publish_map(1, &map);
//! # Ok(()) }
//! ```

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};

use crate::core::MountConfig;
use crate::record::channels::{self, Ch};
use crate::record::{PoseRecord, RecordEvent};

/// The channels the live view serves, in [`Ch`] terms.
pub const LIVE_CHANNELS: [Ch; 8] = [
    Ch::Map,
    Ch::Pose,
    Ch::PoseState,
    Ch::Tf,
    Ch::Points,
    Ch::Ego,
    Ch::Diagnostics,
    Ch::Log,
];

/// How often the `base_link`→`radar` transform is sent again (static, but a late client needs it).
pub const MOUNT_TF_PERIOD: Duration = Duration::from_secs(1);

/// Server settings (the `[live]` config section, [`crate::config::LiveSection`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Address to bind (`127.0.0.1`).
    pub bind: String,
    /// TCP port; 0 picks a free one ([`LiveServer::port`] tells which).
    pub port: u16,
    /// Most maps per second sent; a map that comes sooner waits (only the newest) for [`LiveServer::tick`].
    pub map_rate_hz: f64,
    /// Messages queued per client before its oldest are dropped.
    pub client_backlog: usize,
    /// The name the server advertises.
    pub name: String,
}

impl Default for LiveConfig {
    fn default() -> Self {
        let s = crate::config::LiveSection::default();
        Self::from_section(&s)
    }
}

impl LiveConfig {
    /// From the config section.
    pub fn from_section(s: &crate::config::LiveSection) -> Self {
        Self {
            bind: s.bind.clone(),
            port: s.port,
            map_rate_hz: s.map_rate_hz,
            client_backlog: s.client_backlog,
            name: "radarmap".into(),
        }
    }
}

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The tokio runtime of the server could not be built.
    #[error("live view runtime: {0}")]
    Runtime(std::io::Error),
    /// A channel could not be created.
    #[error("live view channel {topic}: {reason}")]
    Channel { topic: &'static str, reason: String },
    /// The server could not bind or start.
    #[error("live view server on {bind}:{port}: {reason}")]
    Start { bind: String, port: u16, reason: String },
}

/// Counters of a [`LiveServer`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Messages logged to the server (all channels).
    pub messages: u64,
    /// Maps sent.
    pub maps: u64,
    /// Maps superseded by a newer one before their turn under the rate limit.
    pub maps_superseded: u64,
    /// Events that could not be encoded (logged).
    pub encode_errors: u64,
}

#[derive(Default)]
struct Subscriptions {
    /// A client subscribed to `/map` since the last tick: send it the newest map.
    map_subscribed: AtomicBool,
}

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if channel.topic() == channels::TOPIC_MAP {
            self.map_subscribed.store(true, Ordering::SeqCst);
        }
    }
}

struct MapState {
    /// The newest map given, its stamp, and whether it has gone out.
    newest: Option<(u64, ogm::OccupancyArray, bool)>,
    last_sent: Option<Instant>,
}

/// A running Foxglove WebSocket server with radarmap's channels.
pub struct LiveServer {
    // Order matters on drop: the handle stops the server before the runtime goes.
    handle: Option<WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    _context: Arc<Context>,
    channels: HashMap<Ch, Arc<RawChannel>>,
    /// channels beside [`LIVE_CHANNELS`], by topic ([`LiveServer::start_with`])
    extra: HashMap<String, Arc<RawChannel>>,
    subs: Arc<Subscriptions>,
    map: Mutex<MapState>,
    map_period: Duration,
    port: u16,
    messages: AtomicU64,
    maps: AtomicU64,
    maps_superseded: AtomicU64,
    encode_errors: AtomicU64,
}

/// A channel of a process's own beside [`LIVE_CHANNELS`] (the fleet station's `/fleet/status`).
#[derive(Debug, Clone)]
pub struct ExtraChannel {
    /// its topic
    pub topic: String,
    /// its schema and message encoding
    pub schema: channels::SchemaDef,
}

impl LiveServer {
    /// Creates the channels and starts the server.
    pub fn start(cfg: &LiveConfig) -> Result<Self, LiveError> {
        Self::start_with(cfg, &[])
    }

    /// [`LiveServer::start`] with more channels; [`LiveServer::publish_raw`] sends on them.
    pub fn start_with(cfg: &LiveConfig, extra_channels: &[ExtraChannel]) -> Result<Self, LiveError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live-view")
            .enable_all()
            .build()
            .map_err(LiveError::Runtime)?;
        let context = Context::new();
        let mut chans = HashMap::new();
        for ch in LIVE_CHANNELS {
            let def = ch.schema();
            let schema = Schema::new(def.name, def.encoding, def.data);
            let raw = context
                .channel_builder(ch.topic())
                .schema(schema)
                .message_encoding(def.message_encoding)
                .build_raw()
                .map_err(|e| LiveError::Channel {
                    topic: ch.topic(),
                    reason: e.to_string(),
                })?;
            chans.insert(ch, raw);
        }
        let mut extra = HashMap::new();
        for x in extra_channels {
            let def = &x.schema;
            let schema = Schema::new(def.name.clone(), def.encoding.clone(), def.data.clone());
            let raw = context
                .channel_builder(x.topic.as_str())
                .schema(schema)
                .message_encoding(def.message_encoding.clone())
                .build_raw()
                .map_err(|e| LiveError::Channel {
                    topic: "extra",
                    reason: format!("{}: {e}", x.topic),
                })?;
            extra.insert(x.topic.clone(), raw);
        }
        let subs = Arc::new(Subscriptions::default());
        let start_err = |reason: String| LiveError::Start {
            bind: cfg.bind.clone(),
            port: cfg.port,
            reason,
        };
        let server = WebSocketServer::new()
            .name(cfg.name.clone())
            .bind(cfg.bind.clone(), cfg.port)
            .context(&context)
            .message_backlog_size(cfg.client_backlog.max(1))
            .listener(subs.clone())
            .tokio_runtime(runtime.handle());
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| start_err(e.to_string()))?;
        let port = handle.port();
        Ok(Self {
            handle: Some(handle),
            runtime: Some(runtime),
            _context: context,
            channels: chans,
            extra,
            subs,
            map: Mutex::new(MapState {
                newest: None,
                last_sent: None,
            }),
            map_period: Duration::from_secs_f64(1.0 / cfg.map_rate_hz.clamp(1e-3, 2.0)),
            port,
            messages: AtomicU64::new(0),
            maps: AtomicU64::new(0),
            maps_superseded: AtomicU64::new(0),
            encode_errors: AtomicU64::new(0),
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Counters.
    pub fn stats(&self) -> LiveStats {
        LiveStats {
            messages: self.messages.load(Ordering::Relaxed),
            maps: self.maps.load(Ordering::Relaxed),
            maps_superseded: self.maps_superseded.load(Ordering::Relaxed),
            encode_errors: self.encode_errors.load(Ordering::Relaxed),
        }
    }

    fn log(&self, ch: Ch, stamp_ns: u64, bytes: &[u8]) {
        if let Some(c) = self.channels.get(&ch) {
            c.log_with_meta(
                bytes,
                PartialMetadata {
                    log_time: Some(stamp_ns),
                },
            );
            self.messages.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn encode_failed(&self, e: &channels::EncodeError) {
        self.encode_errors.fetch_add(1, Ordering::Relaxed);
        tracing::debug!(error = %e, "live view: message not encoded");
    }

    /// Gives the newest map: it goes out now if the rate limit allows, else at a later [`LiveServer::tick`]
    /// (unless a newer one replaces it first).
    pub fn publish_map(&self, stamp_ns: u64, map: &ogm::OccupancyArray) {
        self.publish_map_owned(stamp_ns, map.clone());
    }

    /// [`LiveServer::publish_map`] without the copy.
    pub fn publish_map_owned(&self, stamp_ns: u64, map: ogm::OccupancyArray) {
        if let Ok(mut m) = self.map.lock() {
            if matches!(m.newest, Some((_, _, false))) {
                self.maps_superseded.fetch_add(1, Ordering::Relaxed);
            }
            m.newest = Some((stamp_ns, map, false));
        }
        self.tick();
    }

    /// Sends the pending map when its turn has come, and the newest map again when a client has just
    /// subscribed to `/map`. Call it a few times a second.
    pub fn tick(&self) {
        let resend = self.subs.map_subscribed.swap(false, Ordering::SeqCst);
        let Ok(mut m) = self.map.lock() else { return };
        let due = m.last_sent.is_none_or(|t| t.elapsed() >= self.map_period);
        let MapState { newest, last_sent } = &mut *m;
        let Some((stamp_ns, map, sent)) = newest.as_mut() else {
            return;
        };
        if !*sent && due && !resend && self.client_count() == 0 {
            // Nobody to send it to: a client that subscribes later gets the newest map then.
            *sent = true;
            *last_sent = Some(Instant::now());
            return;
        }
        if (!*sent && due) || resend {
            let mut buf = Vec::with_capacity(map.data.len() + 256);
            match channels::encode_grid(*stamp_ns, map, &mut buf) {
                Ok(()) => {
                    self.log(Ch::Map, *stamp_ns, &buf);
                    self.maps.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => self.encode_failed(&e),
            }
            if !*sent {
                *sent = true;
                *last_sent = Some(Instant::now());
            }
        }
    }

    /// Sends a pose on `/pose`, `/pose/state` and `/tf` (`map`→`base_link`).
    pub fn publish_pose(&self, p: &PoseRecord) {
        if self.client_count() == 0 {
            return;
        }
        let mut buf = Vec::with_capacity(256);
        match channels::encode_event(&RecordEvent::Pose(*p), &mut buf) {
            Ok(enc) => self.log(enc.ch, p.stamp_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
        match channels::encode_pose_state(p, &mut buf) {
            Ok(()) => self.log(Ch::PoseState, p.stamp_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
        match channels::encode_transform(&channels::pose_transform(p), &mut buf) {
            Ok(()) => self.log(Ch::Tf, p.stamp_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
    }

    /// Sends a transform on `/tf` (any parent and child frames: the fleet station's `map`→`<robot>`).
    pub fn publish_transform(&self, stamp_ns: u64, t: &foxglove::messages::FrameTransform) {
        if self.client_count() == 0 {
            return;
        }
        let mut buf = Vec::with_capacity(128);
        match channels::encode_transform(t, &mut buf) {
            Ok(()) => self.log(Ch::Tf, stamp_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
    }

    /// Sends already encoded bytes on a channel given to [`LiveServer::start_with`]; `false` if there is no
    /// such channel.
    pub fn publish_raw(&self, topic: &str, stamp_ns: u64, bytes: &[u8]) -> bool {
        let Some(c) = self.extra.get(topic) else {
            return false;
        };
        if self.client_count() > 0 {
            c.log_with_meta(
                bytes,
                PartialMetadata {
                    log_time: Some(stamp_ns),
                },
            );
            self.messages.fetch_add(1, Ordering::Relaxed);
        }
        true
    }

    /// Sends the `base_link`→`radar` transform.
    pub fn publish_mount(&self, stamp_ns: u64, mount: &MountConfig) {
        if self.client_count() == 0 {
            return;
        }
        let mut buf = Vec::with_capacity(128);
        match channels::encode_transform(&channels::mount_transform(stamp_ns, mount), &mut buf) {
            Ok(()) => self.log(Ch::Tf, stamp_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
    }

    /// Sends an event on its channel, as the log would write it: poses as [`LiveServer::publish_pose`],
    /// grids as [`LiveServer::publish_map`]; events of log-only channels are ignored.
    pub fn publish_event(&self, ev: &RecordEvent) {
        match ev {
            RecordEvent::Pose(p) => return self.publish_pose(p),
            RecordEvent::Grid { stamp_ns, map } => return self.publish_map(*stamp_ns, map),
            RecordEvent::Detections { .. }
            | RecordEvent::EgoVelocity { .. }
            | RecordEvent::Diagnostics { .. }
            | RecordEvent::Log { .. } => {}
            RecordEvent::RadarRaw { .. }
            | RecordEvent::ImuRaw { .. }
            | RecordEvent::CliExchange { .. }
            | RecordEvent::Control(_) => return,
        }
        if self.client_count() == 0 {
            return;
        }
        let mut buf = Vec::with_capacity(512);
        match channels::encode_event(ev, &mut buf) {
            Ok(enc) => self.log(enc.ch, enc.log_time_ns, &buf),
            Err(e) => self.encode_failed(&e),
        }
    }

    /// Stops the server (clients are disconnected) and its runtime.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(h) = self.handle.take() {
            let done = h.stop();
            if let Some(rt) = &self.runtime {
                // A bounded wait: a client that never reads must not hold the daemon's exit.
                let _ =
                    rt.block_on(async { tokio::time::timeout(Duration::from_secs(2), done.wait()).await });
            }
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_millis(500));
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Whether a live-view event is worth cloning for the server: the channels it serves.
pub fn is_live_event(ev: &RecordEvent) -> bool {
    matches!(
        ev,
        RecordEvent::Pose(_)
            | RecordEvent::Detections { .. }
            | RecordEvent::EgoVelocity { .. }
            | RecordEvent::Diagnostics { .. }
            | RecordEvent::Log { .. }
    )
}
