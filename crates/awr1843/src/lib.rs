//! awr1843: the TI AWR1843BOOST radar running the mmWave SDK 3.x out-of-box ("mmw") demo.
//!
//! What it models (spec: `../shared/spec/awr1843.md`):
//! - [`wire`]: byte views of the data-port packet (40-byte header, TLVs), smoltcp style;
//! - [`FrameDecoder`]: a streaming decoder fed arbitrary UART chunks that yields borrowed [`FrameView`]s,
//!   from which [`Detection`]s (points merged with SNR/noise) are iterated, and counts what it dropped;
//! - [`Frame`]: the owned, typed frame (TLVs 1-9, unknown kept raw) and its byte-exact encoder;
//! - [`cfg`](mod@cfg): the `.cfg` parser and the derived [`RadarParams`] (range/velocity resolution, ...);
//! - [`cli`]: a CLI session over any `Read + Write` port (send a `.cfg`, `sensorStart`, `version`);
//! - [`emulator`]: a byte-level model of the board's CLI, for tests and the simulator;
//! - [`integrity`]: the point arithmetic of the demo's AoA DPU (range grid less the `.cfg`'s range bias, the
//!   64-bin azimuth grid, a continuous z within the field of view with the elevation antenna and none
//!   without, the Doppler grid over `extendedMaxVelocity`'s hypotheses), which catches corrupted payload
//!   bytes, and [`Quantisation::checks`], what applies to a given `.cfg`;
//! - [`port`]: opening the two serial ports.
//!
//! Decoding a capture:
//!
//! ```
//! use awr1843::{DecoderConfig, Frame, FrameDecoder, Point, SideInfo};
//!
//! // Two frames as the board sends them (here made by the encoder).
//! let mut stream = Vec::new();
//! for n in 0..2 {
//!     let p = Point { x_m: 0.5, y_m: 2.0, z_m: 0.0, doppler_mps: -0.1 };
//!     let s = SideInfo { snr_centi_db: 200, noise_centi_db: 700 };
//!     stream.extend(Frame::from_detections(n, &[p], &[s]).to_bytes());
//! }
//! let mut decoder = FrameDecoder::new(DecoderConfig::default());
//! let mut snr_db = Vec::new();
//! decoder.decode_all(&stream, |frame| {
//!     if let Ok(frame) = frame {
//!         snr_db.extend(frame.detections().map(|d| d.snr_db));
//!     }
//! });
//! assert_eq!(decoder.stats().frames_accepted, 2);
//! assert!((snr_db[0] - 20.0).abs() < 1e-4);
//! ```
//!
//! Nothing here panics on any input bytes or `.cfg` text.

pub mod cfg;
pub mod cli;
pub mod decoder;
pub mod emulator;
pub mod frame;
pub mod integrity;
pub mod port;
pub mod wire;

pub use cfg::{CfgError, Config, RadarParams};
pub use cli::{CliError, CliSession, Exchange};
pub use decoder::{DecodeError, DecoderConfig, DecoderStats, FrameDecoder, RejectCounts};
pub use emulator::CliEmulator;
pub use frame::{
    Complex16, Detection, Frame, FrameView, Padding, Point, SideInfo, Stats, Temperature, TlvRepr,
};
pub use integrity::{IntegrityCheck, IntegrityError, Quantisation};
pub use port::{open_cli_port, open_data_port};
pub use wire::{HeaderRepr, TlvType, WireError};
