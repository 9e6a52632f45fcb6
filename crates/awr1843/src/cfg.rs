//! The SDK 3.x mmw demo `.cfg` file: one CLI command per line, `%` comments (spec section 6).
//!
//! ```
//! let cfg = awr1843::cfg::parse(
//!     "% best range resolution\n\
//!      channelCfg 15 5 0\n\
//!      profileCfg 0 77 7 7 200 0 0 20 1 512 2666 0 0 30\n\
//!      chirpCfg 0 0 0 0 0 0 0 1\n\
//!      chirpCfg 1 1 0 0 0 0 0 4\n\
//!      frameCfg 0 1 32 0 66.667 1 0\n",
//! ).unwrap();
//! let p = cfg.params().unwrap();
//! assert_eq!((p.num_tx, p.num_range_bins, p.num_doppler_bins), (2, 512, 32));
//! assert!((p.range_resolution_m - 0.039).abs() < 0.001);
//! ```
//!
//! [`RadarParams`] holds what the demo derives (SDK 3.4 `mmwdemo_rfparser.c`), with `c = 3.0e8` as in the
//! demo. Profile values are used as written (the firmware quantises them to 3.6e9/2^26 Hz steps; the
//! difference is below 1e-6 relative).

use std::fmt;

use thiserror::Error;

/// Speed of light as the demo uses it, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 3.0e8;
/// Fraction of the ADC sampling rate usable as beat frequency (TI `profile_3d.cfg`: "80%").
pub const MAX_BEAT_FRACTION: f64 = 0.8;

/// A `.cfg` error: the line, the command and the field that were wrong.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CfgError {
    /// The command is not one of the SDK 3.x mmw demo's.
    #[error("line {line}: '{command}' is not an SDK 3.x mmw demo command")]
    UnknownCommand {
        /// 1-based line number.
        line: usize,
        /// The command word.
        command: String,
    },
    /// Wrong number of arguments.
    #[error("line {line}: {command} takes {expected} arguments, got {got}")]
    ArgCount {
        /// 1-based line number.
        line: usize,
        /// The command.
        command: &'static str,
        /// What it takes (e.g. "14" or "1 + 2*n").
        expected: &'static str,
        /// What the line has.
        got: usize,
    },
    /// An argument is not a number of the right kind.
    #[error("line {line}: {command} field {field}: '{value}' is not {kind}")]
    Field {
        /// 1-based line number.
        line: usize,
        /// The command.
        command: &'static str,
        /// The field name.
        field: &'static str,
        /// The text found.
        value: String,
        /// The expected kind ("an integer", "a number").
        kind: &'static str,
    },
    /// A command needed to derive the radar parameters is missing.
    #[error("the config has no {command} (needed for {needed_for})")]
    Missing {
        /// The command.
        command: &'static str,
        /// What it is needed for.
        needed_for: &'static str,
    },
    /// The values are inconsistent (e.g. a chirp range with no `chirpCfg`, zero samples).
    #[error("{command} field {field}: {reason}")]
    Invalid {
        /// The command.
        command: &'static str,
        /// The field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// `profileCfg`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileCfg {
    /// Profile id.
    pub profile_id: u32,
    /// Start frequency, GHz.
    pub start_freq_ghz: f64,
    /// Idle time, µs.
    pub idle_time_us: f64,
    /// ADC start time, µs.
    pub adc_start_time_us: f64,
    /// Ramp end time, µs.
    pub ramp_end_time_us: f64,
    /// TX output power back-off code.
    pub tx_out_power: u32,
    /// TX phase shifter code.
    pub tx_phase_shifter: u32,
    /// Frequency slope, MHz/µs.
    pub freq_slope_mhz_per_us: f64,
    /// TX start time, µs.
    pub tx_start_time_us: f64,
    /// ADC samples per chirp.
    pub num_adc_samples: u32,
    /// ADC sampling rate, ksps.
    pub dig_out_sample_rate_ksps: u32,
    /// HPF1 corner code.
    pub hpf_corner_freq1: u32,
    /// HPF2 corner code.
    pub hpf_corner_freq2: u32,
    /// RX gain, dB.
    pub rx_gain_db: u32,
}

/// `chirpCfg`.
#[derive(Debug, Clone, PartialEq)]
pub struct ChirpCfg {
    /// First chirp index.
    pub start_idx: u32,
    /// Last chirp index.
    pub end_idx: u32,
    /// Profile id.
    pub profile_id: u32,
    /// Start frequency variation, Hz code.
    pub start_freq_var: f64,
    /// Slope variation code.
    pub freq_slope_var: f64,
    /// Idle time variation, µs.
    pub idle_time_var_us: f64,
    /// ADC start time variation, µs.
    pub adc_start_time_var_us: f64,
    /// TX enable mask (1 = TX1, 2 = TX2, 4 = TX3).
    pub tx_enable: u32,
}

/// `frameCfg`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameCfg {
    /// First chirp of the frame.
    pub chirp_start_idx: u32,
    /// Last chirp of the frame.
    pub chirp_end_idx: u32,
    /// Loops of the chirp sequence per frame.
    pub num_loops: u32,
    /// Frames to send (0 = infinite).
    pub num_frames: u32,
    /// Frame period, ms.
    pub frame_periodicity_ms: f64,
    /// 1 = software trigger, 2 = hardware.
    pub trigger_select: u32,
    /// Trigger delay, ms.
    pub frame_trigger_delay_ms: f64,
}

/// `guiMonitor`: which TLVs the demo sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GuiMonitor {
    /// Sub-frame (-1 = all).
    pub subframe_idx: i32,
    /// 1 = TLV 1 + TLV 7, 2 = TLV 1 only, 0 = none.
    pub detected_objects: u32,
    /// TLV 2.
    pub log_mag_range: u32,
    /// TLV 3.
    pub noise_profile: u32,
    /// TLV 4 (or 8).
    pub range_azimuth_heat_map: u32,
    /// TLV 5.
    pub range_doppler_heat_map: u32,
    /// TLV 6 (+ 9).
    pub stats_info: u32,
}

/// `cfarCfg`.
#[derive(Debug, Clone, PartialEq)]
pub struct CfarCfg {
    /// Sub-frame (-1 = all).
    pub subframe_idx: i32,
    /// 0 = range, 1 = Doppler.
    pub proc_direction: u32,
    /// CFAR averaging mode.
    pub average_mode: u32,
    /// Window length.
    pub win_len: u32,
    /// Guard length.
    pub guard_len: u32,
    /// Noise divisor shift.
    pub noise_div: u32,
    /// Cyclic mode.
    pub cyclic_mode: u32,
    /// Threshold, dB.
    pub threshold_scale_db: f64,
    /// Peak grouping.
    pub peak_grouping_en: u32,
}

/// One `.cfg` command (the SDK 3.x mmw demo's table, spec section 6).
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)]
pub enum Command {
    SensorStop,
    FlushCfg,
    SensorStart {
        do_reconfig: Option<u32>,
    },
    DfeDataOutputMode {
        mode: u32,
    },
    ChannelCfg {
        rx_channel_en: u32,
        tx_channel_en: u32,
        cascading: u32,
    },
    AdcCfg {
        num_adc_bits: u32,
        adc_output_fmt: u32,
    },
    AdcbufCfg {
        subframe_idx: i32,
        adc_output_fmt: u32,
        sample_swap: u32,
        chan_interleave: u32,
        chirp_threshold: u32,
    },
    ProfileCfg(ProfileCfg),
    ChirpCfg(ChirpCfg),
    FrameCfg(FrameCfg),
    LowPower {
        reserved: u32,
        lp_adc_mode: u32,
    },
    GuiMonitor(GuiMonitor),
    CfarCfg(CfarCfg),
    MultiObjBeamForming {
        subframe_idx: i32,
        enabled: u32,
        threshold: f64,
    },
    CalibDcRangeSig {
        subframe_idx: i32,
        enabled: u32,
        negative_bin_idx: i32,
        positive_bin_idx: i32,
        num_avg_frames: u32,
    },
    ClutterRemoval {
        subframe_idx: i32,
        enabled: u32,
    },
    /// Range bias (m) and (re, im) phase compensation per virtual antenna.
    CompRangeBiasAndRxChanPhase {
        range_bias_m: f64,
        phase: Vec<(f64, f64)>,
    },
    MeasureRangeBiasAndRxChanPhase {
        enabled: u32,
        target_distance_m: f64,
        search_win_m: f64,
    },
    AoaFovCfg {
        subframe_idx: i32,
        min_azimuth_deg: f64,
        max_azimuth_deg: f64,
        min_elevation_deg: f64,
        max_elevation_deg: f64,
    },
    /// Range (m, direction 0) or Doppler (m/s, direction 1) gate.
    CfarFovCfg {
        subframe_idx: i32,
        proc_direction: u32,
        min: f64,
        max: f64,
    },
    ExtendedMaxVelocity {
        subframe_idx: i32,
        enabled: u32,
    },
    CqRxSatMonitor {
        profile: u32,
        sat_mon_sel: u32,
        pri_slice_duration: u32,
        num_slices: u32,
        rx_chan_mask: u32,
    },
    CqSigImgMonitor {
        profile: u32,
        num_slices: u32,
        num_sample_per_slice: u32,
    },
    AnalogMonitor {
        rx_saturation: u32,
        sig_img_band: u32,
    },
    LvdsStreamCfg {
        subframe_idx: i32,
        enable_header: u32,
        data_fmt: u32,
        enable_sw: u32,
    },
    CalibData {
        save: u32,
        restore: u32,
        flash_offset: u32,
    },
    ConfigDataPort {
        baudrate: u32,
        ack_ping: u32,
    },
}

impl Command {
    /// The command word as the CLI spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Command::SensorStop => "sensorStop",
            Command::FlushCfg => "flushCfg",
            Command::SensorStart { .. } => "sensorStart",
            Command::DfeDataOutputMode { .. } => "dfeDataOutputMode",
            Command::ChannelCfg { .. } => "channelCfg",
            Command::AdcCfg { .. } => "adcCfg",
            Command::AdcbufCfg { .. } => "adcbufCfg",
            Command::ProfileCfg(_) => "profileCfg",
            Command::ChirpCfg(_) => "chirpCfg",
            Command::FrameCfg(_) => "frameCfg",
            Command::LowPower { .. } => "lowPower",
            Command::GuiMonitor(_) => "guiMonitor",
            Command::CfarCfg(_) => "cfarCfg",
            Command::MultiObjBeamForming { .. } => "multiObjBeamForming",
            Command::CalibDcRangeSig { .. } => "calibDcRangeSig",
            Command::ClutterRemoval { .. } => "clutterRemoval",
            Command::CompRangeBiasAndRxChanPhase { .. } => "compRangeBiasAndRxChanPhase",
            Command::MeasureRangeBiasAndRxChanPhase { .. } => "measureRangeBiasAndRxChanPhase",
            Command::AoaFovCfg { .. } => "aoaFovCfg",
            Command::CfarFovCfg { .. } => "cfarFovCfg",
            Command::ExtendedMaxVelocity { .. } => "extendedMaxVelocity",
            Command::CqRxSatMonitor { .. } => "CQRxSatMonitor",
            Command::CqSigImgMonitor { .. } => "CQSigImgMonitor",
            Command::AnalogMonitor { .. } => "analogMonitor",
            Command::LvdsStreamCfg { .. } => "lvdsStreamCfg",
            Command::CalibData { .. } => "calibData",
            Command::ConfigDataPort { .. } => "configDataPort",
        }
    }
}

/// The command words of the SDK 3.x mmw demo, in the spec's table order.
pub const COMMAND_NAMES: &[&str] = &[
    "sensorStop",
    "flushCfg",
    "dfeDataOutputMode",
    "channelCfg",
    "adcCfg",
    "adcbufCfg",
    "profileCfg",
    "chirpCfg",
    "frameCfg",
    "lowPower",
    "guiMonitor",
    "cfarCfg",
    "multiObjBeamForming",
    "calibDcRangeSig",
    "clutterRemoval",
    "compRangeBiasAndRxChanPhase",
    "measureRangeBiasAndRxChanPhase",
    "aoaFovCfg",
    "cfarFovCfg",
    "extendedMaxVelocity",
    "CQRxSatMonitor",
    "CQSigImgMonitor",
    "analogMonitor",
    "lvdsStreamCfg",
    "calibData",
    "configDataPort",
    "sensorStart",
];

/// Field reader over one line's arguments.
struct Args<'a> {
    line: usize,
    command: &'static str,
    toks: &'a [&'a str],
    i: usize,
}

impl<'a> Args<'a> {
    fn next(&mut self) -> &'a str {
        let t = self.toks.get(self.i).copied().unwrap_or("");
        self.i += 1;
        t
    }
    fn err(&self, field: &'static str, value: &str, kind: &'static str) -> CfgError {
        CfgError::Field {
            line: self.line,
            command: self.command,
            field,
            value: value.to_string(),
            kind,
        }
    }
    fn u(&mut self, field: &'static str) -> Result<u32, CfgError> {
        let t = self.next();
        let parsed = match t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
            Some(hex) => u32::from_str_radix(hex, 16).ok(),
            None => t.parse::<u32>().ok(),
        };
        parsed.ok_or_else(|| self.err(field, t, "a non-negative integer"))
    }
    fn i(&mut self, field: &'static str) -> Result<i32, CfgError> {
        let t = self.next();
        t.parse::<i32>().map_err(|_| self.err(field, t, "an integer"))
    }
    fn f(&mut self, field: &'static str) -> Result<f64, CfgError> {
        let t = self.next();
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(field, t, "a finite number")),
        }
    }
}

/// Parses one line. `Ok(None)` for a blank or `%` comment line.
pub fn parse_line(line_no: usize, text: &str) -> Result<Option<Command>, CfgError> {
    let text = text.trim();
    if text.is_empty() || text.starts_with('%') {
        return Ok(None);
    }
    let toks: Vec<&str> = text.split_whitespace().collect();
    let (word, rest) = match toks.split_first() {
        Some((w, r)) => (*w, r),
        None => return Ok(None),
    };
    let Some(&command) = COMMAND_NAMES.iter().find(|&&c| c == word) else {
        return Err(CfgError::UnknownCommand {
            line: line_no,
            command: word.to_string(),
        });
    };
    let count = |expected: &'static str, ok: bool| {
        if ok {
            Ok(())
        } else {
            Err(CfgError::ArgCount {
                line: line_no,
                command,
                expected,
                got: rest.len(),
            })
        }
    };
    let n = rest.len();
    let mut a = Args {
        line: line_no,
        command,
        toks: rest,
        i: 0,
    };
    let cmd = match command {
        "sensorStop" => {
            count("0", n == 0)?;
            Command::SensorStop
        }
        "flushCfg" => {
            count("0", n == 0)?;
            Command::FlushCfg
        }
        "sensorStart" => {
            count("0 or 1", n <= 1)?;
            Command::SensorStart {
                do_reconfig: if n == 1 { Some(a.u("doReconfig")?) } else { None },
            }
        }
        "dfeDataOutputMode" => {
            count("1", n == 1)?;
            Command::DfeDataOutputMode {
                mode: a.u("modeType")?,
            }
        }
        "channelCfg" => {
            count("3", n == 3)?;
            Command::ChannelCfg {
                rx_channel_en: a.u("rxChannelEn")?,
                tx_channel_en: a.u("txChannelEn")?,
                cascading: a.u("cascading")?,
            }
        }
        "adcCfg" => {
            count("2", n == 2)?;
            Command::AdcCfg {
                num_adc_bits: a.u("numADCBits")?,
                adc_output_fmt: a.u("adcOutputFmt")?,
            }
        }
        "adcbufCfg" => {
            count("5", n == 5)?;
            Command::AdcbufCfg {
                subframe_idx: a.i("subFrameIdx")?,
                adc_output_fmt: a.u("adcOutputFmt")?,
                sample_swap: a.u("SampleSwap")?,
                chan_interleave: a.u("ChanInterleave")?,
                chirp_threshold: a.u("ChirpThreshold")?,
            }
        }
        "profileCfg" => {
            count("14", n == 14)?;
            Command::ProfileCfg(ProfileCfg {
                profile_id: a.u("profileId")?,
                start_freq_ghz: a.f("startFreq")?,
                idle_time_us: a.f("idleTime")?,
                adc_start_time_us: a.f("adcStartTime")?,
                ramp_end_time_us: a.f("rampEndTime")?,
                tx_out_power: a.u("txOutPower")?,
                tx_phase_shifter: a.u("txPhaseShifter")?,
                freq_slope_mhz_per_us: a.f("freqSlopeConst")?,
                tx_start_time_us: a.f("txStartTime")?,
                num_adc_samples: a.u("numAdcSamples")?,
                dig_out_sample_rate_ksps: a.u("digOutSampleRate")?,
                hpf_corner_freq1: a.u("hpfCornerFreq1")?,
                hpf_corner_freq2: a.u("hpfCornerFreq2")?,
                rx_gain_db: a.u("rxGain")?,
            })
        }
        "chirpCfg" => {
            count("8", n == 8)?;
            Command::ChirpCfg(ChirpCfg {
                start_idx: a.u("startIdx")?,
                end_idx: a.u("endIdx")?,
                profile_id: a.u("profileId")?,
                start_freq_var: a.f("startFreqVar")?,
                freq_slope_var: a.f("freqSlopeVar")?,
                idle_time_var_us: a.f("idleTimeVar")?,
                adc_start_time_var_us: a.f("adcStartTimeVar")?,
                tx_enable: a.u("txEnable")?,
            })
        }
        "frameCfg" => {
            count("7", n == 7)?;
            Command::FrameCfg(FrameCfg {
                chirp_start_idx: a.u("chirpStartIdx")?,
                chirp_end_idx: a.u("chirpEndIdx")?,
                num_loops: a.u("numLoops")?,
                num_frames: a.u("numFrames")?,
                frame_periodicity_ms: a.f("framePeriodicity")?,
                trigger_select: a.u("triggerSelect")?,
                frame_trigger_delay_ms: a.f("frameTriggerDelay")?,
            })
        }
        "lowPower" => {
            count("2", n == 2)?;
            Command::LowPower {
                reserved: a.u("reserved")?,
                lp_adc_mode: a.u("lpAdcMode")?,
            }
        }
        "guiMonitor" => {
            count("7", n == 7)?;
            Command::GuiMonitor(GuiMonitor {
                subframe_idx: a.i("subFrameIdx")?,
                detected_objects: a.u("detectedObjects")?,
                log_mag_range: a.u("logMagRange")?,
                noise_profile: a.u("noiseProfile")?,
                range_azimuth_heat_map: a.u("rangeAzimuthHeatMap")?,
                range_doppler_heat_map: a.u("rangeDopplerHeatMap")?,
                stats_info: a.u("statsInfo")?,
            })
        }
        "cfarCfg" => {
            count("9", n == 9)?;
            Command::CfarCfg(CfarCfg {
                subframe_idx: a.i("subFrameIdx")?,
                proc_direction: a.u("procDirection")?,
                average_mode: a.u("averageMode")?,
                win_len: a.u("winLen")?,
                guard_len: a.u("guardLen")?,
                noise_div: a.u("noiseDiv")?,
                cyclic_mode: a.u("cyclicMode")?,
                threshold_scale_db: a.f("thresholdScale")?,
                peak_grouping_en: a.u("peakGroupingEn")?,
            })
        }
        "multiObjBeamForming" => {
            count("3", n == 3)?;
            Command::MultiObjBeamForming {
                subframe_idx: a.i("subFrameIdx")?,
                enabled: a.u("enabled")?,
                threshold: a.f("threshold")?,
            }
        }
        "calibDcRangeSig" => {
            count("5", n == 5)?;
            Command::CalibDcRangeSig {
                subframe_idx: a.i("subFrameIdx")?,
                enabled: a.u("enabled")?,
                negative_bin_idx: a.i("negativeBinIdx")?,
                positive_bin_idx: a.i("positiveBinIdx")?,
                num_avg_frames: a.u("numAvgFrames")?,
            }
        }
        "clutterRemoval" => {
            count("2", n == 2)?;
            Command::ClutterRemoval {
                subframe_idx: a.i("subFrameIdx")?,
                enabled: a.u("enabled")?,
            }
        }
        "compRangeBiasAndRxChanPhase" => {
            count("1 + 2*n (n = 1..12 re/im pairs)", n >= 3 && n % 2 == 1 && n <= 25)?;
            let range_bias_m = a.f("rangeBias")?;
            let mut phase = Vec::with_capacity(n / 2);
            for _ in 0..n / 2 {
                phase.push((a.f("Re")?, a.f("Im")?));
            }
            Command::CompRangeBiasAndRxChanPhase { range_bias_m, phase }
        }
        "measureRangeBiasAndRxChanPhase" => {
            count("3", n == 3)?;
            Command::MeasureRangeBiasAndRxChanPhase {
                enabled: a.u("enabled")?,
                target_distance_m: a.f("targetDistance")?,
                search_win_m: a.f("searchWin")?,
            }
        }
        "aoaFovCfg" => {
            count("5", n == 5)?;
            Command::AoaFovCfg {
                subframe_idx: a.i("subFrameIdx")?,
                min_azimuth_deg: a.f("minAzimuthDeg")?,
                max_azimuth_deg: a.f("maxAzimuthDeg")?,
                min_elevation_deg: a.f("minElevationDeg")?,
                max_elevation_deg: a.f("maxElevationDeg")?,
            }
        }
        "cfarFovCfg" => {
            count("4", n == 4)?;
            Command::CfarFovCfg {
                subframe_idx: a.i("subFrameIdx")?,
                proc_direction: a.u("procDirection")?,
                min: a.f("min")?,
                max: a.f("max")?,
            }
        }
        "extendedMaxVelocity" => {
            count("2", n == 2)?;
            Command::ExtendedMaxVelocity {
                subframe_idx: a.i("subFrameIdx")?,
                enabled: a.u("enabled")?,
            }
        }
        "CQRxSatMonitor" => {
            count("5", n == 5)?;
            Command::CqRxSatMonitor {
                profile: a.u("profile")?,
                sat_mon_sel: a.u("satMonSel")?,
                pri_slice_duration: a.u("priSliceDuration")?,
                num_slices: a.u("numSlices")?,
                rx_chan_mask: a.u("rxChanMask")?,
            }
        }
        "CQSigImgMonitor" => {
            count("3", n == 3)?;
            Command::CqSigImgMonitor {
                profile: a.u("profile")?,
                num_slices: a.u("numSlices")?,
                num_sample_per_slice: a.u("numSamplePerSlice")?,
            }
        }
        "analogMonitor" => {
            count("2", n == 2)?;
            Command::AnalogMonitor {
                rx_saturation: a.u("rxSaturation")?,
                sig_img_band: a.u("sigImgBand")?,
            }
        }
        "lvdsStreamCfg" => {
            count("4", n == 4)?;
            Command::LvdsStreamCfg {
                subframe_idx: a.i("subFrameIdx")?,
                enable_header: a.u("enableHeader")?,
                data_fmt: a.u("dataFmt")?,
                enable_sw: a.u("enableSW")?,
            }
        }
        "calibData" => {
            count("3", n == 3)?;
            Command::CalibData {
                save: a.u("save")?,
                restore: a.u("restore")?,
                flash_offset: a.u("flashOffset")?,
            }
        }
        "configDataPort" => {
            count("2", n == 2)?;
            Command::ConfigDataPort {
                baudrate: a.u("baudrate")?,
                ack_ping: a.u("ackPing")?,
            }
        }
        _ => {
            return Err(CfgError::UnknownCommand {
                line: line_no,
                command: word.to_string(),
            });
        }
    };
    Ok(Some(cmd))
}

/// A parsed `.cfg`: its commands with their 1-based line numbers and original text.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Config {
    /// `(line number, command, the line as written)` in file order, comments and blanks left out.
    pub lines: Vec<ConfigLine>,
}

/// One command line of a `.cfg`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigLine {
    /// 1-based line number.
    pub line: usize,
    /// The line as written, trimmed.
    pub text: String,
    /// The parsed command.
    pub command: Command,
}

/// `cfg_text` with every line of `command` replaced by `line` (comments and other lines kept), or `None`
/// when the text has no such command: a variant of a board's `.cfg` that differs in one command
/// (`extendedMaxVelocity -1 1`, a calibrated `compRangeBiasAndRxChanPhase`, a narrower `aoaFovCfg`).
pub fn replace_command(cfg_text: &str, command: &str, line: &str) -> Option<String> {
    let mut found = false;
    let mut out = String::with_capacity(cfg_text.len() + line.len());
    for l in cfg_text.lines() {
        if l.split_whitespace().next() == Some(command) {
            found = true;
            out.push_str(line);
        } else {
            out.push_str(l);
        }
        out.push('\n');
    }
    found.then_some(out)
}

/// Parses a whole `.cfg` text. Stops at the first bad line.
pub fn parse(text: &str) -> Result<Config, CfgError> {
    let mut lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        if let Some(command) = parse_line(i + 1, raw)? {
            lines.push(ConfigLine {
                line: i + 1,
                text: raw.trim().to_string(),
                command,
            });
        }
    }
    Ok(Config { lines })
}

impl Config {
    /// The commands in order.
    pub fn commands(&self) -> impl Iterator<Item = &Command> {
        self.lines.iter().map(|l| &l.command)
    }

    /// The last command of this kind (later lines override earlier ones, as on the board).
    fn last<T>(&self, f: impl Fn(&Command) -> Option<T>) -> Option<T> {
        self.commands().filter_map(f).last()
    }

    /// What the demo derives from this config.
    pub fn params(&self) -> Result<RadarParams, CfgError> {
        RadarParams::from_config(self)
    }
}

/// What the demo computes from a config (spec section 6.1).
#[derive(Debug, Clone, PartialEq)]
pub struct RadarParams {
    /// TX antennas used by the frame's chirps.
    pub num_tx: u32,
    /// TX antennas in the azimuth row (TX1 and TX3 on the AWR1843BOOST; TX2 sits λ/2 higher).
    pub num_tx_azimuth: u32,
    /// Whether TX2 (elevation) is used, i.e. the point cloud has meaningful z.
    pub has_elevation: bool,
    /// Enabled RX antennas.
    pub num_rx: u32,
    /// Virtual antennas (`num_tx * num_rx`).
    pub num_virtual_antennas: u32,
    /// Virtual antennas in the azimuth row (`num_tx_azimuth * num_rx`).
    pub num_virtual_azimuth: u32,
    /// ADC samples per chirp.
    pub num_adc_samples: u32,
    /// Range FFT bins (`pow2roundup(num_adc_samples)`); TLV 2 is `2 * num_range_bins` bytes.
    pub num_range_bins: u32,
    /// Chirps per frame.
    pub num_chirps_per_frame: u32,
    /// Doppler FFT bins.
    pub num_doppler_bins: u32,
    /// ADC sampling rate, Hz.
    pub sample_rate_hz: f64,
    /// Chirp slope, Hz/s.
    pub slope_hz_per_s: f64,
    /// Sampled bandwidth, Hz.
    pub bandwidth_hz: f64,
    /// Centre frequency of the sampled chirp, Hz.
    pub carrier_freq_hz: f64,
    /// Chirp repetition time (idle + ramp end), s.
    pub chirp_time_s: f64,
    /// Range resolution `c / 2B`, m.
    pub range_resolution_m: f64,
    /// Range per FFT bin, m.
    pub range_step_m: f64,
    /// Maximum range (80 % of the ADC rate as beat frequency), m.
    pub max_range_m: f64,
    /// Velocity per Doppler bin, m/s.
    pub velocity_resolution_mps: f64,
    /// Maximum unambiguous radial speed (±), m/s.
    pub max_velocity_mps: f64,
    /// Frame period, s.
    pub frame_period_s: f64,
    /// Chirping time per frame, s.
    pub active_frame_time_s: f64,
    /// Azimuth resolution of the virtual array at boresight, `asin(2 / num_virtual_azimuth)`, rad
    /// (the TI visualizer's "Azimuth Resolution(deg)": 14.5 for 2 TX × 4 RX).
    pub azimuth_resolution_rad: f64,
    /// `guiMonitor detectedObjects` (1 = points + side info, 2 = points only), if given.
    pub detected_objects_mode: Option<u32>,
    /// `compRangeBiasAndRxChanPhase` rangeBias, m (0 when absent): the AoA DPU reports
    /// `range = rangeIdx × rangeStep − rangeBias`, clamped at 0.
    pub range_bias_m: f64,
    /// `extendedMaxVelocity` enabled: the AoA DPU tests `num_tx` Doppler hypotheses, so the reported
    /// |velocity| reaches `num_tx` times [`RadarParams::max_velocity_mps`].
    pub extended_max_velocity: bool,
    /// `multiObjBeamForming` enabled: one range-Doppler cell can give two points (two angle peaks).
    pub multi_obj_beam_forming: bool,
    /// `aoaFovCfg` limits, degrees: (min azimuth, max azimuth, min elevation, max elevation); ±90 when absent.
    pub aoa_fov_deg: (f64, f64, f64, f64),
}

fn pow2roundup(n: u32) -> u32 {
    n.max(1).checked_next_power_of_two().unwrap_or(1 << 31)
}

impl RadarParams {
    /// Derives the parameters. Needs `channelCfg`, `profileCfg`, the `chirpCfg`s of the frame, `frameCfg`.
    pub fn from_config(cfg: &Config) -> Result<RadarParams, CfgError> {
        let missing = |command, needed_for| CfgError::Missing { command, needed_for };
        let invalid = |command, field, reason: &str| CfgError::Invalid {
            command,
            field,
            reason: reason.to_string(),
        };
        let (rx_en, _tx_en) = cfg
            .last(|c| match c {
                Command::ChannelCfg {
                    rx_channel_en,
                    tx_channel_en,
                    ..
                } => Some((*rx_channel_en, *tx_channel_en)),
                _ => None,
            })
            .ok_or(missing("channelCfg", "the antenna count"))?;
        let frame = cfg
            .last(|c| match c {
                Command::FrameCfg(f) => Some(f.clone()),
                _ => None,
            })
            .ok_or(missing("frameCfg", "the chirps per frame"))?;
        let profile = cfg
            .last(|c| match c {
                Command::ProfileCfg(p) => Some(p.clone()),
                _ => None,
            })
            .ok_or(missing("profileCfg", "range and velocity"))?;
        if frame.chirp_end_idx < frame.chirp_start_idx {
            return Err(invalid("frameCfg", "chirpEndIdx", "is before chirpStartIdx"));
        }
        // TX mask per chirp index of the frame (later chirpCfg lines override earlier ones).
        let mut tx_mask = 0u32;
        for idx in frame.chirp_start_idx..=frame.chirp_end_idx.min(frame.chirp_start_idx.saturating_add(511))
        {
            let m = cfg.last(|c| match c {
                Command::ChirpCfg(ch) if ch.start_idx <= idx && idx <= ch.end_idx => Some(ch.tx_enable),
                _ => None,
            });
            match m {
                Some(m) => tx_mask |= m,
                None => {
                    return Err(invalid(
                        "chirpCfg",
                        "startIdx",
                        &format!("no chirpCfg covers chirp {idx} of frameCfg"),
                    ));
                }
            }
        }
        let num_tx = tx_mask.count_ones();
        if num_tx == 0 {
            return Err(invalid(
                "chirpCfg",
                "txEnable",
                "no TX antenna enabled in the frame's chirps",
            ));
        }
        let num_tx_azimuth = (tx_mask & 0b101).count_ones();
        let num_rx = (rx_en & 0xF).count_ones();
        if num_rx == 0 {
            return Err(invalid("channelCfg", "rxChannelEn", "no RX antenna enabled"));
        }
        if profile.num_adc_samples == 0 {
            return Err(invalid("profileCfg", "numAdcSamples", "is 0"));
        }
        if profile.dig_out_sample_rate_ksps == 0 {
            return Err(invalid("profileCfg", "digOutSampleRate", "is 0"));
        }
        if profile.freq_slope_mhz_per_us <= 0.0 {
            return Err(invalid("profileCfg", "freqSlopeConst", "must be > 0"));
        }
        let chirp_time_s = (profile.idle_time_us + profile.ramp_end_time_us) * 1e-6;
        if chirp_time_s <= 0.0 {
            return Err(invalid(
                "profileCfg",
                "rampEndTime",
                "idle + ramp end time must be > 0",
            ));
        }
        if frame.num_loops == 0 {
            return Err(invalid("frameCfg", "numLoops", "is 0"));
        }
        let c = SPEED_OF_LIGHT_MPS;
        let num_chirps_per_frame = (frame.chirp_end_idx - frame.chirp_start_idx)
            .saturating_add(1)
            .saturating_mul(frame.num_loops);
        let chirps_per_tx = num_chirps_per_frame / num_tx;
        let num_doppler_bins = if chirps_per_tx <= 4 {
            8
        } else {
            pow2roundup(chirps_per_tx)
        };
        let num_range_bins = pow2roundup(profile.num_adc_samples);
        let fs = f64::from(profile.dig_out_sample_rate_ksps) * 1e3;
        let slope = profile.freq_slope_mhz_per_us * 1e12;
        let n = f64::from(profile.num_adc_samples);
        let bandwidth_hz = slope * n / fs;
        let carrier_freq_hz =
            profile.start_freq_ghz * 1e9 + bandwidth_hz / 2.0 + profile.adc_start_time_us * 1e-6 * slope;
        let num_virtual_azimuth = num_tx_azimuth * num_rx;
        let azimuth_resolution_rad = if num_virtual_azimuth >= 2 {
            (2.0 / f64::from(num_virtual_azimuth)).asin()
        } else {
            std::f64::consts::PI
        };
        let detected_objects_mode = cfg.last(|c| match c {
            Command::GuiMonitor(g) => Some(g.detected_objects),
            _ => None,
        });
        let range_bias_m = cfg
            .last(|c| match c {
                Command::CompRangeBiasAndRxChanPhase { range_bias_m, .. } => Some(*range_bias_m),
                _ => None,
            })
            .unwrap_or(0.0);
        if !range_bias_m.is_finite() {
            return Err(invalid(
                "compRangeBiasAndRxChanPhase",
                "rangeBias",
                "is not a finite number",
            ));
        }
        let extended_max_velocity = cfg
            .last(|c| match c {
                Command::ExtendedMaxVelocity { enabled, .. } => Some(*enabled != 0),
                _ => None,
            })
            .unwrap_or(false);
        let multi_obj_beam_forming = cfg
            .last(|c| match c {
                Command::MultiObjBeamForming { enabled, .. } => Some(*enabled != 0),
                _ => None,
            })
            .unwrap_or(false);
        let aoa_fov_deg = cfg
            .last(|c| match c {
                Command::AoaFovCfg {
                    min_azimuth_deg,
                    max_azimuth_deg,
                    min_elevation_deg,
                    max_elevation_deg,
                    ..
                } => Some((
                    *min_azimuth_deg,
                    *max_azimuth_deg,
                    *min_elevation_deg,
                    *max_elevation_deg,
                )),
                _ => None,
            })
            .unwrap_or((-90.0, 90.0, -90.0, 90.0));
        Ok(RadarParams {
            num_tx,
            num_tx_azimuth,
            has_elevation: tx_mask & 0b010 != 0,
            num_rx,
            num_virtual_antennas: num_tx * num_rx,
            num_virtual_azimuth,
            num_adc_samples: profile.num_adc_samples,
            num_range_bins,
            num_chirps_per_frame,
            num_doppler_bins,
            sample_rate_hz: fs,
            slope_hz_per_s: slope,
            bandwidth_hz,
            carrier_freq_hz,
            chirp_time_s,
            range_resolution_m: c / (2.0 * bandwidth_hz),
            range_step_m: c * fs / (2.0 * slope * f64::from(num_range_bins)),
            max_range_m: MAX_BEAT_FRACTION * fs * c / (2.0 * slope),
            velocity_resolution_mps: c
                / (2.0 * f64::from(num_doppler_bins) * f64::from(num_tx) * carrier_freq_hz * chirp_time_s),
            max_velocity_mps: c / (4.0 * carrier_freq_hz * chirp_time_s * f64::from(num_tx)),
            frame_period_s: frame.frame_periodicity_ms * 1e-3,
            active_frame_time_s: f64::from(num_chirps_per_frame) * chirp_time_s,
            azimuth_resolution_rad,
            detected_objects_mode,
            range_bias_m,
            extended_max_velocity,
            multi_obj_beam_forming,
            aoa_fov_deg,
        })
    }
}

impl fmt::Display for RadarParams {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "TX {} (azimuth {}, elevation {}), RX {}, virtual {}",
            self.num_tx, self.num_tx_azimuth, self.has_elevation, self.num_rx, self.num_virtual_antennas
        )?;
        writeln!(
            f,
            "range: {} bins, resolution {:.4} m, max {:.2} m",
            self.num_range_bins, self.range_resolution_m, self.max_range_m
        )?;
        writeln!(
            f,
            "Doppler: {} bins, resolution {:.3} m/s, max ±{:.2} m/s",
            self.num_doppler_bins, self.velocity_resolution_mps, self.max_velocity_mps
        )?;
        writeln!(
            f,
            "azimuth resolution {:.1} deg",
            self.azimuth_resolution_rad.to_degrees()
        )?;
        write!(f, "frame period {:.3} ms", self.frame_period_s * 1e3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replace_command_swaps_one_command_and_keeps_the_rest() {
        let text = "% a comment\nchannelCfg 15 5 0\nextendedMaxVelocity 0 0\nsensorStart\n";
        let out = replace_command(text, "extendedMaxVelocity", "extendedMaxVelocity -1 1").unwrap();
        assert_eq!(
            out,
            "% a comment\nchannelCfg 15 5 0\nextendedMaxVelocity -1 1\nsensorStart\n"
        );
        assert_eq!(
            replace_command(text, "aoaFovCfg", "aoaFovCfg -1 -90 90 -10 10"),
            None
        );
    }

    fn params(profile: &str, chirps: &[&str], frame: &str, channel: &str) -> RadarParams {
        let mut text = format!("channelCfg {channel}\nprofileCfg {profile}\n");
        for c in chirps {
            text += &format!("chirpCfg {c}\n");
        }
        text += &format!("frameCfg {frame}\n");
        parse(&text).unwrap().params().unwrap()
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn worked_example_thesis_6843_3d() {
        let p = params(
            "0 77 7 7 200 0 0 20 1 512 2666 0 0 30",
            &["0 0 0 0 0 0 0 1", "1 1 0 0 0 0 0 4"],
            "0 1 32 0 66.667 1 0",
            "15 5 0",
        );
        assert_eq!((p.num_tx, p.num_range_bins, p.num_doppler_bins), (2, 512, 32));
        assert!(
            close(p.range_resolution_m, 0.039, 0.0005),
            "{}",
            p.range_resolution_m
        );
        assert!(close(p.max_range_m, 16.0, 0.05), "{}", p.max_range_m);
        assert!(
            close(p.velocity_resolution_mps, 0.143, 0.0005),
            "{}",
            p.velocity_resolution_mps
        );
        assert!(close(p.max_velocity_mps, 2.29, 0.005), "{}", p.max_velocity_mps);
        assert!(close(p.frame_period_s, 0.066667, 1e-6));
        assert!(close(p.azimuth_resolution_rad.to_degrees(), 14.5, 0.05));
        assert!(!p.has_elevation);
    }

    #[test]
    fn worked_example_libri_mer2() {
        let p = params(
            "0 77 429 7 57.14 0 0 70 1 256 5209 0 0 30",
            &["0 0 0 0 0 0 0 1", "1 1 0 0 0 0 0 4"],
            "0 1 16 0 100 1 0",
            "15 5 0",
        );
        assert_eq!((p.num_tx, p.num_range_bins, p.num_doppler_bins), (2, 256, 16));
        assert!(
            close(p.range_resolution_m, 0.0436, 0.00005),
            "{}",
            p.range_resolution_m
        );
        assert!(close(p.max_range_m, 8.93, 0.005), "{}", p.max_range_m);
        assert!(
            close(p.velocity_resolution_mps, 0.122, 0.0005),
            "{}",
            p.velocity_resolution_mps
        );
        assert!(close(p.max_velocity_mps, 0.97, 0.005), "{}", p.max_velocity_mps);
        assert!(close(p.frame_period_s, 0.1, 1e-9));
    }

    #[test]
    fn worked_example_ti_profile_3d_three_tx() {
        let p = params(
            "0 77 7 3 39 0 0 100 1 256 7200 0 0 30",
            &["0 0 0 0 0 0 0 1", "1 1 0 0 0 0 0 4", "2 2 0 0 0 0 0 2"],
            "0 2 32 0 100 1 0",
            "15 7 0",
        );
        assert_eq!((p.num_tx, p.num_range_bins, p.num_doppler_bins), (3, 256, 32));
        assert!(
            close(p.range_resolution_m, 0.042, 0.0005),
            "{}",
            p.range_resolution_m
        );
        assert!(close(p.max_range_m, 8.64, 0.005), "{}", p.max_range_m);
        assert!(
            close(p.velocity_resolution_mps, 0.43, 0.005),
            "{}",
            p.velocity_resolution_mps
        );
        assert!(close(p.max_velocity_mps, 6.9, 0.05), "{}", p.max_velocity_mps);
        assert!(p.has_elevation);
        assert_eq!(p.num_virtual_azimuth, 8);
    }

    #[test]
    fn errors_name_line_and_field() {
        let e =
            parse("% c\nchannelCfg 15 5 0\nprofileCfg 0 77 7 7 2x0 0 0 20 1 512 2666 0 0 30\n").unwrap_err();
        assert_eq!(
            e,
            CfgError::Field {
                line: 3,
                command: "profileCfg",
                field: "rampEndTime",
                value: "2x0".into(),
                kind: "a finite number"
            }
        );
        assert!(e.to_string().contains("line 3"));
        let e = parse("\nframeCfg 0 1 32 0 66.667 1\n").unwrap_err();
        assert!(matches!(
            e,
            CfgError::ArgCount {
                line: 2,
                command: "frameCfg",
                got: 6,
                ..
            }
        ));
        let e = parse("frobnicate 1 2\n").unwrap_err();
        assert!(matches!(e, CfgError::UnknownCommand { line: 1, .. }));
        let e = parse("channelCfg 15 5 0\n").unwrap().params().unwrap_err();
        assert!(matches!(
            e,
            CfgError::Missing {
                command: "frameCfg",
                ..
            }
        ));
    }

    #[test]
    fn extreme_chirp_indices_do_not_overflow() {
        let text = "channelCfg 15 5 0\nprofileCfg 0 77 7 7 200 0 0 20 1 512 2666 0 0 30\n\
            chirpCfg 0 4294967295 0 0 0 0 0 1\nframeCfg 0 4294967295 4294967295 0 66.667 1 0\n";
        let p = parse(text).unwrap().params().unwrap();
        assert_eq!(p.num_chirps_per_frame, u32::MAX);
        assert_eq!(p.num_tx, 1);
    }

    #[test]
    fn crlf_lines_and_hex_offsets_parse() {
        let c = parse("sensorStop\r\ncalibData 0 0 0x1F0000\r\n").unwrap();
        assert_eq!(
            c.lines[1].command,
            Command::CalibData {
                save: 0,
                restore: 0,
                flash_offset: 0x1F0000
            }
        );
        assert_eq!(c.lines[1].line, 2);
    }
}
