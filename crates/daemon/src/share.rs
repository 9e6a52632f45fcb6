//! The live map and pose over iceoryx2 shared memory.
//!
//! Three services, all defined in this one module so that whichever process creates a service first (the
//! daemon, `radarmap listen`, a planner) creates it with the same settings:
//!
//! | service | pattern | payload | QoS |
//! |---|---|---|---|
//! | `radarmap/map` | publish-subscribe | [`MapHeader`] user header + `[i8]` cells (ROS `OccupancyGrid`: -1 unknown, 0..100) | history 1, the slice grows with the map |
//! | `radarmap/pose` | publish-subscribe | [`PoseMsg`] | history 1 |
//! | `radarmap/map/updated` | event | event id = the map's sequence number modulo 256 ([`MAP_EVENT_ID_MAX`] + 1) | - |
//!
//! A late subscriber gets the latest map at once: the service keeps a history of one and the publisher calls
//! `update_connections()` every [`UPDATE_CONNECTIONS_PERIOD`] (without that call iceoryx2 never delivers the
//! history to a subscriber that joins while the publisher is idle).
//!
//! The header types are `#[repr(C)]` with stable `#[type_name]`s, so C, C++ and Python clients of iceoryx2
//! can open the services with structs of the same layout (see `examples/listen_map.py`, a Python client).
//!
//! Ports of `ipc::Service` are `!Send`: a [`Publisher`] lives on the thread that created it. The daemon runs it
//! on a dedicated thread fed by a bounded channel ([`run_publisher`]).

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// The occupancy-grid service.
pub const MAP_SERVICE: &str = "radarmap/map";
/// The pose service.
pub const POSE_SERVICE: &str = "radarmap/pose";
/// The "a new map is out" event service.
pub const MAP_EVENT_SERVICE: &str = "radarmap/map/updated";
/// How often the publisher thread pushes history to late subscribers.
pub const UPDATE_CONNECTIONS_PERIOD: Duration = Duration::from_millis(50);
/// The largest event id of `radarmap/map/updated` (iceoryx2's default, set explicitly: an id above it makes
/// `notify` fail, so the event carries the map's sequence number modulo 256).
pub const MAP_EVENT_ID_MAX: usize = 255;
/// Subscribers a service accepts.
pub const MAX_SUBSCRIBERS: usize = 8;
/// Samples a subscriber buffers before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 2;
/// The initial cell capacity of a map sample (400 x 400 cells); larger maps reallocate (power of two).
pub const INITIAL_MAP_CELLS: usize = 400 * 400;

/// iceoryx2's built-in root path on Linux (nodes and services directory), what every radarmap process uses
/// unless its config overrides it.
pub const DEFAULT_ROOT_PATH: &str = "/tmp/iceoryx2/";
/// iceoryx2's built-in prefix of its files in `/dev/shm`.
pub const DEFAULT_PREFIX: &str = "iox2_";

/// The root path and prefix a [`ShareConfig`] resolves to (for `check-config` and log lines); an error when
/// its file cannot be loaded.
pub fn effective_paths(cfg: &ShareConfig) -> Result<(String, String), ShareError> {
    let c = iox_config(cfg)?;
    let root = String::from_utf8_lossy(c.global.root_path().as_bytes()).into_owned();
    let prefix = String::from_utf8_lossy(c.global.prefix.as_bytes()).into_owned();
    Ok((root, prefix))
}

/// A frame name as fixed bytes (NUL padded), readable from C.
pub type FrameId = [u8; 16];

/// Encodes a frame name into a [`FrameId`], truncating at 15 bytes.
pub fn frame_id(name: &str) -> FrameId {
    let mut out = [0u8; 16];
    for (dst, src) in out.iter_mut().take(15).zip(name.bytes()) {
        *dst = src;
    }
    out
}

/// Decodes a [`FrameId`].
pub fn frame_name(id: &FrameId) -> String {
    let end = id.iter().position(|&b| b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

/// The user header of a `radarmap/map` sample. The payload is `width * height` int8 cells, row-major, row 0 at
/// the minimum y (the ROS `nav_msgs/OccupancyGrid` convention).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("radarmap::MapHeader")]
pub struct MapHeader {
    /// Increases by one per published map.
    pub seq: u64,
    /// Host monotonic time of the newest input in the map, in nanoseconds.
    pub stamp_ns: u64,
    /// Columns (cells along x).
    pub width: u32,
    /// Rows (cells along y).
    pub height: u32,
    /// Cell edge in metres.
    pub resolution_m: f32,
    /// Map-frame x of the corner of cell (0, 0), metres.
    pub origin_x_m: f32,
    /// Map-frame y of the corner of cell (0, 0), metres.
    pub origin_y_m: f32,
    /// Rotation of the grid in the map frame, radians (always 0 for radarmap's axis-aligned grid).
    pub origin_yaw_rad: f32,
    /// The frame the origin is expressed in (`map`).
    pub frame_id: FrameId,
}

impl MapHeader {
    /// The header of `array` in `frame` (`map`, or `building` for the fleet's fused map), stamped with the
    /// newest input in it; `seq` is set by the publisher.
    pub fn for_array(array: &ogm::OccupancyArray, stamp_ns: u64, frame: &str) -> MapHeader {
        MapHeader {
            seq: 0,
            stamp_ns,
            width: array.width,
            height: array.height,
            resolution_m: array.resolution_m as f32,
            origin_x_m: array.origin_x_m as f32,
            origin_y_m: array.origin_y_m as f32,
            origin_yaw_rad: 0.0,
            frame_id: frame_id(frame),
        }
    }
}

/// A `radarmap/pose` sample: the EKF pose of the robot in the map frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("radarmap::PoseMsg")]
pub struct PoseMsg {
    /// Increases by one per published pose.
    pub seq: u64,
    /// Host monotonic time of the estimate, nanoseconds.
    pub stamp_ns: u64,
    /// Position in the map frame, metres.
    pub x_m: f64,
    /// Position in the map frame, metres.
    pub y_m: f64,
    /// Heading in the map frame, radians, CCW positive, in (-pi, pi].
    pub yaw_rad: f64,
    /// Forward body velocity, m/s.
    pub v_forward_mps: f64,
    /// Lateral body velocity (to the left), m/s.
    pub v_lateral_mps: f64,
    /// Yaw rate, rad/s, CCW positive.
    pub yaw_rate_rps: f64,
    /// Row-major 3x3 covariance of (x, y, yaw).
    pub covariance: [f64; 9],
    /// The frame of the pose (`map`).
    pub frame_id: FrameId,
}

/// A map as the publisher takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMsg {
    /// Header (its `seq` is assigned by the publisher when zero).
    pub header: MapHeader,
    /// `width * height` cells.
    pub cells: Vec<i8>,
}

/// Where iceoryx2 keeps its files; every participant must agree.
///
/// The default (no file, no overrides) is iceoryx2's built-in configuration: root path
/// [`DEFAULT_ROOT_PATH`] (`/tmp/iceoryx2/`), shared-memory prefix [`DEFAULT_PREFIX`] (`iox2_`). radarmap never
/// uses iceoryx2's implicit config-file lookup (`./config/iceoryx2.toml`, `~/.config/iceoryx2/...`,
/// `/etc/iceoryx2/...`): a file found there by one process and not by another (another working directory,
/// another user) would split publisher and subscribers. So `radarmap run`, `radarmap demo`, `radarmap listen`
/// and any iceoryx2 client that starts from `Config::default()` agree with no file installed; a file named in
/// `[share] iceoryx2_config` (or `listen --iceoryx2-config`) only overrides, and so do `root_path`/`prefix`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ShareConfig {
    /// An iceoryx2 TOML config file to load; `None` uses iceoryx2's built-in defaults (see above).
    pub iceoryx2_config: Option<PathBuf>,
    /// Overrides the root path (nodes and services directory) of that config.
    pub root_path: Option<PathBuf>,
    /// Overrides the prefix of the files in `/dev/shm` (tests use a unique one so that runs in parallel do not
    /// meet; deployments keep iceoryx2's `iox2_`).
    pub prefix: Option<String>,
}

/// Errors of the shared-memory outputs.
#[derive(Debug, thiserror::Error)]
pub enum ShareError {
    /// The iceoryx2 config file could not be loaded.
    #[error("iceoryx2 config {path}: {reason}")]
    Config { path: PathBuf, reason: String },
    /// A path is not usable by iceoryx2 (too long, not UTF-8).
    #[error("iceoryx2 path {path}: {reason}")]
    Path { path: PathBuf, reason: String },
    /// The node could not be created.
    #[error("iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be opened or created (after cleaning up dead nodes and retrying).
    #[error("iceoryx2 service {service}: {reason}")]
    Service { service: &'static str, reason: String },
    /// A port could not be created.
    #[error("iceoryx2 port on {service}: {reason}")]
    Port { service: &'static str, reason: String },
    /// Sending or receiving failed.
    #[error("iceoryx2 {op} on {service}: {reason}")]
    Io {
        service: &'static str,
        op: &'static str,
        reason: String,
    },
    /// The received map's payload does not match its header.
    #[error("map sample seq {seq}: {len} cells for a {width} x {height} header")]
    BadMap {
        seq: u64,
        len: usize,
        width: u32,
        height: u32,
    },
}

fn iox_config(cfg: &ShareConfig) -> Result<Config, ShareError> {
    let mut config = match &cfg.iceoryx2_config {
        Some(path) => {
            let fp = file_path(path)?;
            Config::from_file(&fp).map_err(|e| ShareError::Config {
                path: path.clone(),
                reason: format!("{e:?}"),
            })?
        }
        // Not `Config::global_config()`: that one reads whatever file iceoryx2's lookup finds first.
        None => Config::default(),
    };
    if let Some(root) = &cfg.root_path {
        let mut s = root.to_string_lossy().into_owned();
        if !s.ends_with('/') {
            s.push('/');
        }
        let p = iceoryx2::prelude::Path::new(s.as_bytes()).map_err(|e| ShareError::Path {
            path: root.clone(),
            reason: format!("{e:?}"),
        })?;
        config.global.set_root_path(&p);
    }
    if let Some(prefix) = &cfg.prefix {
        config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| ShareError::Path {
            path: PathBuf::from(prefix),
            reason: format!("prefix: {e:?}"),
        })?;
    }
    Ok(config)
}

fn file_path(path: &Path) -> Result<FilePath, ShareError> {
    let s = path.to_string_lossy();
    FilePath::new(s.as_bytes()).map_err(|e| ShareError::Path {
        path: path.to_path_buf(),
        reason: format!("{e:?}"),
    })
}

/// Creates an iceoryx2 node with radarmap's settings. Creating a node also removes the resources of dead
/// nodes (a daemon killed with SIGKILL).
pub fn create_node(name: &str, cfg: &ShareConfig) -> Result<Node<ipc::Service>, ShareError> {
    let config = iox_config(cfg)?;
    let node_name: NodeName = name
        .try_into()
        .map_err(|e| ShareError::Node(format!("name {name:?}: {e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        // The daemon handles SIGINT/SIGTERM itself; iceoryx2 must not swallow them.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ShareError::Node(format!("{e:?}")))
}

/// Map service factory.
pub type MapService = publish_subscribe::PortFactory<ipc::Service, [i8], MapHeader>;
/// Pose service factory.
pub type PoseService = publish_subscribe::PortFactory<ipc::Service, PoseMsg, ()>;
/// Map event service factory.
pub type MapEventService = event::PortFactory<ipc::Service>;

/// How many times a service open is retried after cleaning up dead nodes.
const SERVICE_RETRIES: usize = 3;

fn with_cleanup<T, E: std::fmt::Debug>(
    node: &Node<ipc::Service>,
    service: &'static str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, ShareError> {
    let mut last = String::new();
    for attempt in 0..=SERVICE_RETRIES {
        match open() {
            Ok(s) => return Ok(s),
            Err(e) => {
                last = format!("{e:?}");
                // ServiceInCorruptedState and IncompatibleTypes after a crash are cured by removing the
                // dead node's resources (iceoryx2 issues #619, #927, #1584).
                let state = node.try_cleanup_dead_nodes();
                tracing::warn!(
                    service,
                    attempt,
                    error = %last,
                    cleanups = state.cleanups,
                    failed_cleanups = state.failed_cleanups,
                    "iceoryx2 service could not be opened; cleaned up dead nodes and retrying"
                );
                std::thread::sleep(Duration::from_millis(20 << attempt));
            }
        }
    }
    Err(ShareError::Service {
        service,
        reason: last,
    })
}

/// A port-creation failure on `service`, for `map_err`.
fn port_error<E: std::fmt::Debug>(service: &'static str) -> impl FnOnce(E) -> ShareError {
    move |e| ShareError::Port {
        service,
        reason: format!("{e:?}"),
    }
}

fn service_name(service: &'static str) -> Result<ServiceName, ShareError> {
    service.try_into().map_err(|e| ShareError::Service {
        service,
        reason: format!("{e:?}"),
    })
}

/// Opens or creates `radarmap/map` with its one QoS.
pub fn map_service(node: &Node<ipc::Service>) -> Result<MapService, ShareError> {
    let name = service_name(MAP_SERVICE)?;
    with_cleanup(node, MAP_SERVICE, || {
        node.service_builder(&name)
            .publish_subscribe::<[i8]>()
            .user_header::<MapHeader>()
            .history_size(1)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(2)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// Opens or creates `radarmap/pose` with its one QoS.
pub fn pose_service(node: &Node<ipc::Service>) -> Result<PoseService, ShareError> {
    let name = service_name(POSE_SERVICE)?;
    with_cleanup(node, POSE_SERVICE, || {
        node.service_builder(&name)
            .publish_subscribe::<PoseMsg>()
            .history_size(1)
            .subscriber_max_buffer_size(16)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(2)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

/// Opens or creates `radarmap/map/updated`.
pub fn map_event_service(node: &Node<ipc::Service>) -> Result<MapEventService, ShareError> {
    let name = service_name(MAP_EVENT_SERVICE)?;
    with_cleanup(node, MAP_EVENT_SERVICE, || {
        node.service_builder(&name)
            .event()
            .max_notifiers(4)
            .max_listeners(MAX_SUBSCRIBERS)
            .event_id_max_value(MAP_EVENT_ID_MAX)
            .open_or_create()
    })
}

/// Counters of the publisher.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PublisherStats {
    /// Maps sent.
    pub maps: u64,
    /// Poses sent.
    pub poses: u64,
    /// Sends that failed (logged).
    pub errors: u64,
}

/// The daemon's side: publishes maps and poses and wakes listeners.
pub struct Publisher {
    node: Node<ipc::Service>,
    map: iceoryx2::port::publisher::Publisher<ipc::Service, [i8], MapHeader>,
    pose: iceoryx2::port::publisher::Publisher<ipc::Service, PoseMsg, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    map_seq: u64,
    pose_seq: u64,
    stats: PublisherStats,
    // Services must outlive their ports.
    _services: (MapService, PoseService, MapEventService),
}

impl Publisher {
    /// Creates the node, the services and the ports.
    pub fn new(cfg: &ShareConfig) -> Result<Self, ShareError> {
        let node = create_node("radarmap", cfg)?;
        let map_svc = map_service(&node)?;
        let pose_svc = pose_service(&node)?;
        let ev_svc = map_event_service(&node)?;
        let map = map_svc
            .publisher_builder()
            .initial_max_slice_len(INITIAL_MAP_CELLS)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(port_error(MAP_SERVICE))?;
        let pose = pose_svc
            .publisher_builder()
            .create()
            .map_err(port_error(POSE_SERVICE))?;
        let notifier = ev_svc
            .notifier_builder()
            .create()
            .map_err(port_error(MAP_EVENT_SERVICE))?;
        Ok(Self {
            node,
            map,
            pose,
            notifier,
            map_seq: 0,
            pose_seq: 0,
            stats: PublisherStats::default(),
            _services: (map_svc, pose_svc, ev_svc),
        })
    }

    /// Publishes a map; returns the sequence number it went out with.
    pub fn publish_map(&mut self, header: MapHeader, cells: &[i8]) -> Result<u64, ShareError> {
        let expected = header.width as usize * header.height as usize;
        if cells.len() != expected {
            return Err(ShareError::BadMap {
                seq: header.seq,
                len: cells.len(),
                width: header.width,
                height: header.height,
            });
        }
        self.map_seq += 1;
        let mut header = header;
        header.seq = self.map_seq;
        let io = |op, e: &dyn std::fmt::Debug| ShareError::Io {
            service: MAP_SERVICE,
            op,
            reason: format!("{e:?}"),
        };
        let mut sample = self
            .map
            .loan_slice_uninit(cells.len())
            .map_err(|e| io("loan", &e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(cells);
        sample.send().map_err(|e| io("send", &e))?;
        self.stats.maps += 1;
        // The event id carries the sequence number modulo 256: a listener can tell whether it missed one.
        let id = EventId::new((header.seq % (MAP_EVENT_ID_MAX as u64 + 1)) as usize);
        if let Err(e) = self.notifier.notify_with_custom_event_id(id) {
            self.stats.errors += 1;
            tracing::warn!(error = ?e, "map event notify failed");
        }
        Ok(header.seq)
    }

    /// Publishes a pose.
    pub fn publish_pose(&mut self, pose: PoseMsg) -> Result<u64, ShareError> {
        self.pose_seq += 1;
        let mut pose = pose;
        pose.seq = self.pose_seq;
        let sample = self.pose.loan_uninit().map_err(|e| ShareError::Io {
            service: POSE_SERVICE,
            op: "loan",
            reason: format!("{e:?}"),
        })?;
        sample.write_payload(pose).send().map_err(|e| ShareError::Io {
            service: POSE_SERVICE,
            op: "send",
            reason: format!("{e:?}"),
        })?;
        self.stats.poses += 1;
        Ok(pose.seq)
    }

    /// Delivers history to subscribers that joined since the last call. Call it every
    /// [`UPDATE_CONNECTIONS_PERIOD`].
    pub fn update_connections(&mut self) {
        if let Err(e) = self.map.update_connections() {
            self.stats.errors += 1;
            tracing::debug!(error = ?e, "map update_connections");
        }
        if let Err(e) = self.pose.update_connections() {
            self.stats.errors += 1;
            tracing::debug!(error = ?e, "pose update_connections");
        }
    }

    /// Counters.
    pub fn stats(&self) -> PublisherStats {
        self.stats
    }

    /// The node (for diagnostics).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }
}

/// What the publisher thread takes.
#[derive(Debug, Clone)]
pub enum ShareMsg {
    /// A new map.
    Map(MapMsg),
    /// A new pose.
    Pose(PoseMsg),
}

/// Environment variable naming a directory into which [`run_publisher`] writes every map it publishes, as
/// `map-SEQ.pgm` (SEQ zero-padded to 10 digits; the ROS1 map_saver PGM that `radarmap listen --out` and
/// `radarmap replay` write). For tests and debugging: it costs a file write per map.
pub const DUMP_DIR_ENV: &str = "RADARMAP_SHARE_DUMP_DIR";

/// The file [`run_publisher`] dumps the map of sequence number `seq` to (see [`DUMP_DIR_ENV`]).
pub fn dump_path(dir: &Path, seq: u64) -> PathBuf {
    dir.join(format!("map-{seq:010}.pgm"))
}

/// Writes one published map into the dump directory, atomically (a reader never sees half a file).
fn dump_map(dir: &Path, seq: u64, m: &MapMsg) -> std::io::Result<()> {
    let mut header = m.header;
    header.seq = seq;
    let array = to_occupancy_array(&ReceivedMap {
        header,
        cells: m.cells.clone(),
    });
    let pgm = ogm::map_saver_pgm(&array, ogm::MapSaverFlavor::Ros1);
    let path = dump_path(dir, seq);
    let tmp = path.with_extension("pgm.tmp");
    std::fs::write(&tmp, pgm)?;
    std::fs::rename(&tmp, &path)
}

/// Runs a [`Publisher`] on the current thread until the channel closes: the body of the daemon's sharing
/// thread. `on_published` is told the sequence number of every map sent. With [`DUMP_DIR_ENV`] set, every
/// published map is also written there.
pub fn run_publisher(
    cfg: &ShareConfig,
    rx: Receiver<ShareMsg>,
    mut on_published: impl FnMut(u64, &MapMsg),
) -> Result<PublisherStats, ShareError> {
    let mut publisher = Publisher::new(cfg)?;
    let dump_dir = std::env::var_os(DUMP_DIR_ENV).map(PathBuf::from);
    if let Some(dir) = &dump_dir {
        tracing::info!(dir = %dir.display(), "writing every published map ({DUMP_DIR_ENV})");
        if let Err(e) = std::fs::create_dir_all(dir) {
            tracing::warn!(dir = %dir.display(), error = %e, "map dump directory");
        }
    }
    let mut last_update = Instant::now();
    loop {
        match rx.recv_timeout(UPDATE_CONNECTIONS_PERIOD) {
            Ok(ShareMsg::Map(m)) => match publisher.publish_map(m.header, &m.cells) {
                Ok(seq) => {
                    if let Some(dir) = &dump_dir
                        && let Err(e) = dump_map(dir, seq, &m)
                    {
                        publisher.stats.errors += 1;
                        tracing::warn!(seq, error = %e, "map not dumped");
                    }
                    on_published(seq, &m)
                }
                Err(e) => {
                    publisher.stats.errors += 1;
                    tracing::warn!(error = %e, "map not published");
                }
            },
            Ok(ShareMsg::Pose(p)) => {
                if let Err(e) = publisher.publish_pose(p) {
                    publisher.stats.errors += 1;
                    tracing::debug!(error = %e, "pose not published");
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if last_update.elapsed() >= UPDATE_CONNECTIONS_PERIOD {
            publisher.update_connections();
            last_update = Instant::now();
        }
    }
    Ok(publisher.stats())
}

/// A received map.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedMap {
    /// Its header.
    pub header: MapHeader,
    /// Its cells.
    pub cells: Vec<i8>,
}

/// The 64-bit FNV-1a hash of a map's cells (as bytes), which `radarmap listen` prints: two clients (listen,
/// a Foxglove client) can tell that they got the same map.
pub fn cells_fnv1a(cells: &[i8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &c in cells {
        h ^= u64::from(c as u8);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A received map as the grid crate's array (for export).
pub fn to_occupancy_array(map: &ReceivedMap) -> ogm::OccupancyArray {
    ogm::OccupancyArray {
        width: map.header.width,
        height: map.header.height,
        resolution_m: f64::from(map.header.resolution_m),
        origin_x_m: f64::from(map.header.origin_x_m),
        origin_y_m: f64::from(map.header.origin_y_m),
        data: map.cells.clone(),
    }
}

/// A client: subscribes to maps and poses, waits on the map event.
pub struct Subscriber {
    _node: Node<ipc::Service>,
    map: iceoryx2::port::subscriber::Subscriber<ipc::Service, [i8], MapHeader>,
    pose: iceoryx2::port::subscriber::Subscriber<ipc::Service, PoseMsg, ()>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    _services: (MapService, PoseService, MapEventService),
}

impl Subscriber {
    /// Connects to the services (creating them with the shared QoS when the daemon is not up yet).
    pub fn new(name: &str, cfg: &ShareConfig) -> Result<Self, ShareError> {
        let node = create_node(name, cfg)?;
        let map_svc = map_service(&node)?;
        let pose_svc = pose_service(&node)?;
        let ev_svc = map_event_service(&node)?;
        let map = map_svc
            .subscriber_builder()
            .history_request(1)
            .create()
            .map_err(port_error(MAP_SERVICE))?;
        let pose = pose_svc
            .subscriber_builder()
            .history_request(1)
            .create()
            .map_err(port_error(POSE_SERVICE))?;
        let listener = ev_svc
            .listener_builder()
            .create()
            .map_err(port_error(MAP_EVENT_SERVICE))?;
        Ok(Self {
            _node: node,
            map,
            pose,
            listener,
            _services: (map_svc, pose_svc, ev_svc),
        })
    }

    /// The newest map waiting, if any (older ones waiting are skipped).
    pub fn latest_map(&self) -> Result<Option<ReceivedMap>, ShareError> {
        let mut latest = None;
        loop {
            let sample = self.map.receive().map_err(|e| ShareError::Io {
                service: MAP_SERVICE,
                op: "receive",
                reason: format!("{e:?}"),
            })?;
            let Some(sample) = sample else { break };
            let header = *sample.user_header();
            let cells = sample.payload();
            let expected = header.width as usize * header.height as usize;
            if cells.len() != expected {
                return Err(ShareError::BadMap {
                    seq: header.seq,
                    len: cells.len(),
                    width: header.width,
                    height: header.height,
                });
            }
            latest = Some(ReceivedMap {
                header,
                cells: cells.to_vec(),
            });
        }
        Ok(latest)
    }

    /// The newest pose waiting, if any.
    pub fn latest_pose(&self) -> Result<Option<PoseMsg>, ShareError> {
        let mut latest = None;
        while let Some(sample) = self.pose.receive().map_err(|e| ShareError::Io {
            service: POSE_SERVICE,
            op: "receive",
            reason: format!("{e:?}"),
        })? {
            latest = Some(*sample.payload());
        }
        Ok(latest)
    }

    /// Waits up to `timeout` for the map event; returns whether one arrived.
    pub fn wait_map_event(&self, timeout: Duration) -> Result<bool, ShareError> {
        let mut woke = false;
        self.listener
            .timed_wait(|_activation| woke = true, timeout)
            .map_err(|e| ShareError::Io {
                service: MAP_EVENT_SERVICE,
                op: "wait",
                reason: format!("{e:?}"),
            })?;
        Ok(woke)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_id_round_trips_and_truncates() {
        assert_eq!(frame_name(&frame_id("map")), "map");
        let long = frame_name(&frame_id("a_very_long_frame_name"));
        assert_eq!(long.len(), 15);
    }

    #[test]
    fn header_layout_is_stable_for_foreign_clients() {
        // 8 + 8 + 4 * 6 + 16 = 56 bytes, 8-aligned: what examples/listen_map.py declares.
        assert_eq!(std::mem::size_of::<MapHeader>(), 56);
        assert_eq!(std::mem::align_of::<MapHeader>(), 8);
        assert_eq!(std::mem::size_of::<PoseMsg>(), 8 * 2 + 8 * 6 + 8 * 9 + 16);
    }
}
