//! `radarmap inspect`: decode a raw data-port capture and print a summary (or JSON lines).
//!
//! The capture is the raw byte stream of the radar's data port (the TI visualizer's `.dat` files are
//! exactly that). It is fed to the same streaming decoder the daemon uses, in UART-sized chunks, so what
//! `inspect` reports (frames, dropped bytes, rejected packets, frame-number gaps) is what the daemon would
//! see live.

use std::collections::BTreeMap;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;

use awr1843::{DecoderConfig, FrameDecoder, FrameView, RejectCounts};

/// Arguments of `radarmap inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The raw capture (data-port bytes, e.g. a TI visualizer `.dat` file).
    pub capture: PathBuf,
    /// The radar `.cfg` that produced it: prints the radar parameters, and checks every frame against it
    /// with the daemon's integrity checks (each frame's result and reason; in `--json`, per frame).
    #[arg(long)]
    pub cfg: Option<PathBuf>,
    /// Print one JSON object per frame and a summary line.
    #[arg(long)]
    pub json: bool,
}

/// Errors of `radarmap inspect`.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The capture or the `.cfg` cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The `.cfg` is invalid (the error names the line and the field).
    #[error("{path}: {source}")]
    Cfg {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: awr1843::CfgError,
    },
    /// Writing the output failed.
    #[error("cannot write the output: {0}")]
    Write(io::Error),
}

/// Bytes per decoder push: about what a 921 600 baud UART delivers in 10 ms.
const CHUNK_BYTES: usize = 1024;

/// Rejected packets quoted in the human summary.
const MAX_EXAMPLES: usize = 3;

#[derive(Debug, Default)]
struct Summary {
    frames: u64,
    points: u64,
    min_points: Option<usize>,
    max_points: usize,
    frames_with_side_info: u64,
    tlv_counts: BTreeMap<u32, u64>,
    first_frame_number: Option<u32>,
    last_frame_number: Option<u32>,
    errors: Vec<String>,
    /// Per frame (with `--cfg`): frame number and the integrity result.
    integrity: Vec<(u32, Result<(), awr1843::IntegrityError>)>,
}

/// The integrity result of a frame against the `.cfg`, as the daemon's core judges it (grids and layout,
/// then the header against the previous accepted frame).
fn integrity_of(
    f: &FrameView<'_>,
    q: &awr1843::Quantisation,
    headers: &mut awr1843::integrity::HeaderContinuity,
) -> Result<(), awr1843::IntegrityError> {
    match f
        .check_integrity(q)
        .and_then(|()| headers.check(f.header()).map(|_| ()))
    {
        Ok(()) => {
            headers.accept(f.header());
            Ok(())
        }
        Err(e) => {
            headers.reject(f.header());
            Err(e)
        }
    }
}

fn integrity_json(r: &Result<(), awr1843::IntegrityError>) -> serde_json::Value {
    match r {
        Ok(()) => serde_json::json!({ "ok": true }),
        Err(e) => serde_json::json!({ "ok": false, "check": e.check().name(), "reason": e.to_string() }),
    }
}

impl Summary {
    fn add(&mut self, f: &FrameView<'_>) {
        let n = f.num_points();
        self.frames += 1;
        self.points += n as u64;
        self.min_points = Some(self.min_points.map_or(n, |m| m.min(n)));
        self.max_points = self.max_points.max(n);
        self.frames_with_side_info += u64::from(f.has_side_info());
        for t in f.tlv_types() {
            *self.tlv_counts.entry(u32::from(t)).or_default() += 1;
        }
        self.first_frame_number.get_or_insert(f.frame_number());
        self.last_frame_number = Some(f.frame_number());
    }
}

/// The f32 as the shortest decimal that reads back as the same f32 (so 99.7 prints as 99.7, not
/// 99.70000457763672); NaN and infinities become JSON null.
fn short(x: f32) -> serde_json::Value {
    x.to_string()
        .parse::<f64>()
        .ok()
        .and_then(serde_json::Number::from_f64)
        .map_or(serde_json::Value::Null, Into::into)
}

fn frame_json(f: &FrameView<'_>) -> serde_json::Value {
    let points: Vec<serde_json::Value> = f
        .detections()
        .map(|d| {
            serde_json::json!({
                "x": short(d.x_m), "y": short(d.y_m), "z": short(d.z_m), "v": short(d.doppler_mps),
                "snr_db": short(d.snr_db), "noise_db": short(d.noise_db),
            })
        })
        .collect();
    serde_json::json!({
        "frame_number": f.frame_number(),
        "subframe": f.subframe_number(),
        "num_points": f.num_points(),
        "points": points,
        "tlv_types": f.tlv_types().map(u32::from).collect::<Vec<_>>(),
    })
}

fn reasons(r: &RejectCounts) -> Vec<(&'static str, u64)> {
    [
        ("people-counting lab packet", r.people_counting),
        ("SDK 1.x/2.x packet", r.legacy_sdk),
        ("SDK major > 3", r.version),
        ("unknown platform", r.platform),
        ("bad totalPacketLen", r.packet_length),
        ("too many TLVs", r.num_tlvs),
        ("bad TLV length", r.tlv),
        ("bad padding", r.padding),
        ("cut by next magic word", r.cut),
        ("truncated at end of capture", r.truncated_at_end),
    ]
    .into_iter()
    .filter(|(_, n)| *n > 0)
    .collect()
}

fn tlv_name(t: u32) -> &'static str {
    match t {
        1 => "detected points",
        2 => "range profile",
        3 => "noise profile",
        4 => "azimuth static heat map",
        5 => "range-Doppler heat map",
        6 => "stats",
        7 => "side info (SNR, noise)",
        8 => "azimuth/elevation heat map",
        9 => "temperature",
        _ => "unknown",
    }
}

/// Runs `radarmap inspect`.
pub fn run(args: &InspectArgs) -> Result<(), InspectError> {
    let bytes = std::fs::read(&args.capture).map_err(|source| InspectError::Read {
        path: args.capture.clone(),
        source,
    })?;
    let params = match &args.cfg {
        None => None,
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| InspectError::Read {
                path: path.clone(),
                source,
            })?;
            let cfg = awr1843::cfg::parse(&text).map_err(|source| InspectError::Cfg {
                path: path.clone(),
                source,
            })?;
            Some(cfg.params().map_err(|source| InspectError::Cfg {
                path: path.clone(),
                source,
            })?)
        }
    };
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    match report(args, &bytes, params.as_ref(), &mut out).and_then(|()| out.flush()) {
        // `radarmap inspect x --json | head` closes the pipe early: not an error.
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(()),
        r => r.map_err(InspectError::Write),
    }
}

fn report(
    args: &InspectArgs,
    bytes: &[u8],
    params: Option<&awr1843::RadarParams>,
    out: &mut impl Write,
) -> io::Result<()> {
    let mut decoder = FrameDecoder::new(DecoderConfig::default());
    let mut summary = Summary::default();
    let mut write_result = Ok(());
    let quantisation = params.map(awr1843::Quantisation::from_params);
    let mut headers =
        awr1843::integrity::HeaderContinuity::new(quantisation.map_or(0.0, |q| q.frame_period_s));
    for chunk in bytes.chunks(CHUNK_BYTES) {
        decoder.decode_all(chunk, |r| match r {
            Ok(f) => {
                summary.add(&f);
                let integrity = quantisation.as_ref().map(|q| integrity_of(&f, q, &mut headers));
                if args.json && write_result.is_ok() {
                    let mut j = frame_json(&f);
                    if let (Some(r), Some(obj)) = (&integrity, j.as_object_mut()) {
                        obj.insert("integrity".into(), integrity_json(r));
                    }
                    write_result = writeln!(out, "{j}");
                }
                if let Some(r) = integrity {
                    summary.integrity.push((f.frame_number(), r));
                }
            }
            Err(e) => {
                if summary.errors.len() < MAX_EXAMPLES {
                    summary.errors.push(e.to_string());
                }
            }
        });
        std::mem::replace(&mut write_result, Ok(()))?;
    }
    decoder.finish();
    let st = *decoder.stats();
    let failed: Vec<&(u32, Result<(), awr1843::IntegrityError>)> =
        summary.integrity.iter().filter(|(_, r)| r.is_err()).collect();
    let mut by_check: BTreeMap<&'static str, u64> = BTreeMap::new();
    for (_, r) in &failed {
        if let Err(e) = r {
            *by_check.entry(e.check().name()).or_default() += 1;
        }
    }
    if args.json {
        let mut summary_json = serde_json::json!({
            "frames": st.frames_accepted,
            "dropped_bytes": st.bytes_skipped,
            "rejected": st.frames_rejected.total(),
            "gaps": st.frame_gaps,
            "missing_frames": st.frames_missing,
            "truncated_at_end": st.frames_rejected.truncated_at_end,
        });
        if let (Some(q), Some(obj)) = (&quantisation, summary_json.as_object_mut()) {
            obj.insert(
                "integrity".into(),
                serde_json::json!({
                    "checked": summary.integrity.len(),
                    "failed": failed.len(),
                    "failed_by_check": by_check,
                    "checks": q.checks(),
                }),
            );
        }
        return writeln!(out, "{}", serde_json::json!({ "summary": summary_json }));
    }
    writeln!(out, "{}: {} bytes", args.capture.display(), bytes.len())?;
    let numbers = match (summary.first_frame_number, summary.last_frame_number) {
        (Some(a), Some(b)) => format!(" (frame numbers {a}..{b})"),
        _ => String::new(),
    };
    writeln!(out, "frames: {}{numbers}", summary.frames)?;
    if summary.frames > 0 {
        writeln!(
            out,
            "points per frame: min {} / mean {:.1} / max {} ({} points; {} frames with side info)",
            summary.min_points.unwrap_or(0),
            summary.points as f64 / summary.frames as f64,
            summary.max_points,
            summary.points,
            summary.frames_with_side_info
        )?;
    }
    writeln!(out, "TLV types:")?;
    for (t, n) in &summary.tlv_counts {
        writeln!(out, "  {t:>4} {:<28} in {n} frames", tlv_name(*t))?;
    }
    writeln!(out, "dropped bytes: {}", st.bytes_skipped)?;
    writeln!(out, "rejected packets: {}", st.frames_rejected.total())?;
    for (why, n) in reasons(&st.frames_rejected) {
        writeln!(out, "  {n} {why}")?;
    }
    for e in &summary.errors {
        writeln!(out, "  e.g. {e}")?;
    }
    writeln!(
        out,
        "frame gaps: {} ({} frames missing)",
        st.frame_gaps, st.frames_missing
    )?;
    if let Some(p) = params {
        writeln!(
            out,
            "radar parameters ({}):",
            args.cfg
                .as_ref()
                .map_or(String::new(), |c| c.display().to_string())
        )?;
        for line in p.to_string().lines() {
            writeln!(out, "  {line}")?;
        }
    }
    if let Some(q) = &quantisation {
        writeln!(
            out,
            "integrity checks (what the daemon's core applies with this .cfg):"
        )?;
        for c in q.checks() {
            writeln!(out, "  {c}")?;
        }
        writeln!(
            out,
            "integrity: {} of {} frames pass{}",
            summary.integrity.len() - failed.len(),
            summary.integrity.len(),
            if by_check.is_empty() {
                String::new()
            } else {
                format!(
                    "; failed: {}",
                    by_check
                        .iter()
                        .map(|(k, n)| format!("{k} {n}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        )?;
        // Each frame's result: consecutive passing frames on one line, every failing frame with its reason.
        let mut i = 0;
        while let Some((first, r)) = summary.integrity.get(i) {
            match r {
                Ok(()) => {
                    let mut j = i;
                    while summary.integrity.get(j + 1).is_some_and(|(_, r)| r.is_ok()) {
                        j += 1;
                    }
                    let last = summary.integrity.get(j).map_or(*first, |(n, _)| *n);
                    if j > i {
                        writeln!(out, "  frames {first}..{last}: ok ({} frames)", j - i + 1)?;
                    } else {
                        writeln!(out, "  frame {first}: ok")?;
                    }
                    i = j + 1;
                }
                Err(e) => {
                    writeln!(out, "  frame {first}: REJECTED ({}): {e}", e.check().name())?;
                    i += 1;
                }
            }
        }
        if !failed.is_empty() {
            let first = failed
                .iter()
                .find_map(|(_, r)| r.as_ref().err())
                .map(|e| e.check().likely_cause());
            if let Some(cause) = first {
                writeln!(out, "likely cause: {cause}")?;
            }
        }
    }
    Ok(())
}
