//! The point-cloud grids hold on every real capture (so the integrity check never drops a good frame), and a
//! corrupted payload byte is caught.

use std::path::{Path, PathBuf};

use awr1843::integrity::{Continuity, HeaderContinuity};
use awr1843::{DecoderConfig, Frame, FrameDecoder, HeaderRepr, Point, Quantisation, SideInfo};

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/awr1843");
    if p.is_dir() {
        Some(p)
    } else {
        println!("SKIPPED: ../shared not found");
        None
    }
}

fn quantisation(cfg: &Path) -> Quantisation {
    let text = std::fs::read_to_string(cfg).expect("read cfg");
    let params = awr1843::cfg::parse(&text)
        .expect("parse")
        .params()
        .expect("params");
    Quantisation::from_params(&params)
}

#[test]
fn every_point_of_the_real_captures_with_a_cfg_is_on_the_demo_grids() {
    let Some(dir) = shared() else { return };
    for (dat, cfg) in [
        ("dynmer1.dat", "dynmer1.cfg"),
        (
            "xwr18xx_processed_stream_2023_03_07T13_00_32_465_officeTest.dat",
            "xwr18xx_profile_2023_03_07T13_00_35_471.cfg",
        ),
        (
            "BROKEN_xwr18xx_processed_stream_2023_03_07T12_33_18_296_DirectWalk15m.dat",
            "xwr18xx_profile_2023_03_07T12_31_48_004.cfg",
        ),
    ] {
        let q = quantisation(&dir.join(cfg));
        let bytes = std::fs::read(dir.join(dat)).expect("read capture");
        let mut dec = FrameDecoder::new(DecoderConfig::default());
        let (mut frames, mut points) = (0, 0);
        let mut headers = HeaderContinuity::new(q.frame_period_s);
        let mut worst_shift_m = 0.0f32;
        dec.decode_all(&bytes, |f| {
            if let Ok(f) = f {
                frames += 1;
                points += f.num_points();
                if let Err(e) = f.check_integrity(&q) {
                    panic!("{dat} frame {}: {e}", f.frame_number());
                }
                match headers.check(f.header()) {
                    Ok(c) => assert!(
                        frames == 1 || c == Continuity::Follows { gap_frames: 1 },
                        "{dat} frame {}: {c:?}",
                        f.frame_number()
                    ),
                    Err(e) => panic!("{dat}: {e}"),
                }
                headers.accept(f.header());
                // Snapping to the grids moves a real point by float32 rounding only.
                for (a, b) in f.detections().zip(f.canonical_detections(&q)) {
                    for (u, v) in [(a.x_m, b.x_m), (a.y_m, b.y_m), (a.z_m, b.z_m)] {
                        worst_shift_m = worst_shift_m.max((u - v).abs());
                    }
                    assert_eq!((a.snr_db, a.noise_db), (b.snr_db, b.noise_db));
                    assert!((a.doppler_mps - b.doppler_mps).abs() < 1e-4, "{dat}: {a:?} {b:?}");
                }
            }
        });
        assert!(frames > 0 && points > 0, "{dat}");
        assert!(
            worst_shift_m < 1e-4,
            "{dat}: snapping moved a point by {worst_shift_m} m"
        );
    }
}

fn on_grid_frame() -> (Vec<u8>, Quantisation) {
    let q = Quantisation {
        range_step_m: 0.04,
        doppler_step_mps: 0.125,
        max_range_m: 20.0,
        max_velocity_mps: 2.0,
        frame_period_s: 0.1,
        side_info: Some(true),
        ..Quantisation::default()
    };
    let mut points = Vec::new();
    let mut side = Vec::new();
    for i in 0..20u32 {
        let range = f64::from(20 + i * 7) * q.range_step_m;
        let wx = f64::from(i as i32 - 10) * 2.0 / 64.0;
        let x = range * wx;
        let y = (range * range - x * x).sqrt();
        points.push(Point {
            x_m: x as f32,
            y_m: y as f32,
            z_m: 0.0,
            doppler_mps: (f64::from(i % 5) * 0.125) as f32,
        });
        side.push(SideInfo {
            snr_centi_db: 150 + i as i16,
            noise_centi_db: 600,
        });
    }
    (Frame::from_detections(7, &points, &side).to_bytes(), q)
}

#[test]
fn a_flipped_byte_that_moves_a_point_by_more_than_a_tenth_of_a_millimetre_is_caught() {
    let (bytes, q) = on_grid_frame();
    let check = |b: &[u8]| {
        let f = awr1843::FrameView::parse(b, 1 << 16).expect("framing still valid");
        f.check_integrity(&q)
    };
    assert!(check(&bytes).is_ok(), "the clean frame is on the grids");
    // TLV 1's payload starts after the 40-byte header and the 8-byte TLV header.
    let payload = 48;
    let (mut caught, mut harmless) = (0, 0);
    for point in 0..20 {
        for field in 0..4 {
            for byte in 0..4 {
                let at = payload + point * 16 + field * 4 + byte;
                let mut b = bytes.clone();
                b[at] ^= 0x5A;
                let word = at - byte;
                let before =
                    f32::from_le_bytes([bytes[word], bytes[word + 1], bytes[word + 2], bytes[word + 3]]);
                let after = f32::from_le_bytes([b[word], b[word + 1], b[word + 2], b[word + 3]]);
                let change = (f64::from(after) - f64::from(before)).abs();
                match check(&b) {
                    Err(_) => caught += 1,
                    Ok(()) => {
                        assert!(
                            change < 1e-4,
                            "point {point} field {field} byte {byte}: a change of {change} passed the check"
                        );
                        harmless += 1;
                    }
                }
            }
        }
    }
    assert!(caught > harmless, "caught {caught}, harmless misses {harmless}");
}

#[test]
fn an_absurd_snr_is_caught() {
    let (bytes, q) = on_grid_frame();
    let mut b = bytes.clone();
    // TLV 7 follows TLV 1 (20 points x 16 bytes) and its 8-byte header; the SNR's high byte.
    let side = 48 + 20 * 16 + 8;
    b[side + 1] ^= 0x40;
    let f = awr1843::FrameView::parse(&b, 1 << 16).expect("framing");
    assert!(matches!(
        f.check_integrity(&q),
        Err(awr1843::IntegrityError::SideInfo { .. })
    ));
}

#[test]
fn snapping_makes_a_sub_tolerance_change_bit_identical_and_is_the_identity_on_grid_points() {
    let (bytes, q) = on_grid_frame();
    let view = |b: &[u8]| -> Vec<awr1843::Detection> {
        let f = awr1843::FrameView::parse(b, 1 << 16).expect("framing");
        assert!(f.check_integrity(&q).is_ok());
        f.canonical_detections(&q).collect()
    };
    let clean = view(&bytes);
    let f = awr1843::FrameView::parse(&bytes, 1 << 16).expect("framing");
    assert_eq!(
        clean,
        f.detections().collect::<Vec<_>>(),
        "grid points stay as they are"
    );
    let mut changed = 0;
    for point in 0..20 {
        for field in 0..4 {
            let mut b = bytes.clone();
            // The lowest mantissa byte: below the check's tolerance.
            b[48 + point * 16 + field * 4] ^= 0x01;
            let f = awr1843::FrameView::parse(&b, 1 << 16).expect("framing");
            if f.check_integrity(&q).is_ok() {
                changed += usize::from(f.detections().collect::<Vec<_>>() != clean);
                assert_eq!(view(&b), clean, "point {point} field {field}");
            }
        }
    }
    assert!(changed > 40, "{changed} sub-tolerance changes tested");
}

fn set_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn an_unknown_or_repeated_tlv_type_and_missing_points_or_side_info_are_caught() {
    let (bytes, q) = on_grid_frame();
    let check = |b: &[u8]| {
        awr1843::FrameView::parse(b, 1 << 16)
            .expect("framing")
            .check_integrity(&q)
    };
    // TLV 1's type word at 40, TLV 7's at 48 + 20 * 16.
    let side = 48 + 20 * 16;
    for (at, tlv_type) in [(40, 0x41), (side, 0x107), (side, 0)] {
        let mut b = bytes.clone();
        set_u32(&mut b, at, tlv_type);
        assert!(
            matches!(check(&b), Err(awr1843::IntegrityError::TlvType { .. })),
            "type {tlv_type:#x} at {at}"
        );
    }
    // TLV 1 as a noise profile (3, length a multiple of 2): numDetectedObj > 0 without points.
    let mut b = bytes.clone();
    set_u32(&mut b, 40, 3);
    assert!(matches!(check(&b), Err(awr1843::IntegrityError::Layout { .. })));
    // TLV 7 as a range-Doppler heat map (5): points without side info although guiMonitor asks for it.
    let mut b = bytes.clone();
    set_u32(&mut b, side, 5);
    assert!(matches!(check(&b), Err(awr1843::IntegrityError::Layout { .. })));
    // Sub-frame 1.
    let mut b = bytes.clone();
    set_u32(&mut b, 36, 1);
    assert!(matches!(check(&b), Err(awr1843::IntegrityError::Subframe { .. })));
}

#[test]
fn a_doppler_beyond_the_unambiguous_range_is_caught() {
    let (bytes, q) = on_grid_frame();
    let mut b = bytes.clone();
    // Point 3's Doppler (3 × 0.125) times 16: on the grid, beyond 16 bins.
    let at = 48 + 3 * 16 + 12;
    set_u32(&mut b, at, (3.0f32 * 0.125 * 16.0).to_bits());
    let f = awr1843::FrameView::parse(&b, 1 << 16).expect("framing");
    assert!(matches!(
        f.check_integrity(&q),
        Err(awr1843::IntegrityError::Doppler { .. })
    ));
}

fn header(frame_number: u32, time_cpu_cycles: u32) -> HeaderRepr {
    HeaderRepr {
        version: awr1843::frame::DEFAULT_VERSION,
        total_packet_len: 64,
        platform: awr1843::wire::platform::XWR18XX,
        frame_number,
        time_cpu_cycles,
        num_detected_obj: 0,
        num_tlvs: 1,
        subframe_number: 0,
    }
}

#[test]
fn frame_number_and_cycle_counter_must_agree_a_real_gap_passes_and_a_restart_resynchronises() {
    // 100 ms frames: 20 M cycles each.
    let period = 20_000_000u32;
    let mut c = HeaderContinuity::new(0.1);
    let at = |n: u32| header(n, n.wrapping_mul(period).wrapping_add(12_345));
    assert_eq!(c.check(&at(10)), Ok(Continuity::First));
    c.accept(&at(10));
    assert_eq!(c.check(&at(11)), Ok(Continuity::Follows { gap_frames: 1 }));
    // 40 frames lost (the cycle counter wraps every 214 frames: a gap of 300 passes too).
    assert_eq!(c.check(&at(51)), Ok(Continuity::Follows { gap_frames: 41 }));
    assert_eq!(c.check(&at(310)), Ok(Continuity::Follows { gap_frames: 300 }));
    // Jitter of 2 ms passes.
    assert!(c.check(&header(11, at(11).time_cpu_cycles + 400_000)).is_ok());
    // A corrupted frame number (the next frame's cycles), a corrupted cycle counter, the same frame
    // again, an older one, another version.
    for bad in [
        header(12, at(11).time_cpu_cycles),
        header(11 + 256, at(11).time_cpu_cycles),
        header(11, at(11).time_cpu_cycles.wrapping_add(5_000_000)),
        at(10),
        at(9),
        HeaderRepr {
            version: 0x0305_0104,
            ..at(11)
        },
    ] {
        assert!(
            matches!(c.check(&bad), Err(awr1843::IntegrityError::Header { .. })),
            "{bad:?}"
        );
        c.reject(&bad);
    }
    c.accept(&at(11));
    // The radar restarts: frame numbers from 0 and another cycle offset. The first frame is refused, the
    // second follows it and resynchronises.
    let restart = |n: u32| header(n, n.wrapping_mul(period).wrapping_add(3_000_000_000));
    assert!(c.check(&restart(0)).is_err());
    c.reject(&restart(0));
    assert_eq!(c.check(&restart(1)), Ok(Continuity::Resynced { gap_frames: 1 }));
    c.accept(&restart(1));
    assert_eq!(c.check(&restart(2)), Ok(Continuity::Follows { gap_frames: 1 }));
}

/// A frame built as `AoAProcHWA_XYZestimation` computes its points, in float32: `range = idx × step − bias`,
/// `Wx = 2k/64`, with elevation a continuous `Wz`, `y = sqrt(range² − x² − z²)`, and Doppler indices up to
/// `hypotheses × N/2`.
fn firmware_frame(q: &Quantisation, hypotheses: i32, duplicate_cells: bool) -> Vec<u8> {
    let step = q.range_step_m as f32;
    let bias = q.range_bias_m as f32;
    let mut points = Vec::new();
    let mut side = Vec::new();
    let n_doppler = (q.max_velocity_mps / q.doppler_step_mps) as i32 / hypotheses * 2;
    for i in 0..24i32 {
        let range_idx = 12 + i * 9;
        let range = (range_idx as f32 * step - bias).max(0.0);
        let k = i - 12;
        let wx = 2.0 * k as f32 / 64.0;
        let x = range * wx;
        let wz = if q.elevation {
            // A continuous elevation: floor below, walls level, a table top above.
            [-0.21f32, 0.0137, 0.3309, -0.0571][i as usize % 4]
        } else {
            0.0
        };
        let z = range * wz;
        let temp = range * range - x * x - z * z;
        if temp <= 0.0 {
            continue;
        }
        let doppler_idx = (i * 5) % (n_doppler * hypotheses) - n_doppler * hypotheses / 2;
        let p = Point {
            x_m: x,
            y_m: temp.sqrt(),
            z_m: z,
            doppler_mps: (q.doppler_step_mps as f32) * doppler_idx as f32,
        };
        points.push(p);
        side.push(SideInfo {
            snr_centi_db: 150 + i as i16,
            noise_centi_db: 600,
        });
        if duplicate_cells {
            // multiObjBeamForming: a second angle peak in the same range-Doppler cell.
            let wx2 = 2.0 * (k + 7) as f32 / 64.0;
            let x2 = range * wx2;
            let t2 = range * range - x2 * x2 - z * z;
            if t2 > 0.0 {
                points.push(Point {
                    x_m: x2,
                    y_m: t2.sqrt(),
                    ..p
                });
                side.push(SideInfo {
                    snr_centi_db: 120,
                    noise_centi_db: 600,
                });
            }
        }
    }
    Frame::from_detections(3, &points, &side).to_bytes()
}

fn variant(cfg_edit: impl Fn(String) -> String) -> Quantisation {
    let base = include_str!("../../../config/radar.cfg");
    let text = cfg_edit(base.to_string());
    let params = awr1843::cfg::parse(&text)
        .expect("parse")
        .params()
        .expect("params");
    Quantisation::from_params(&params)
}

fn three_tx(s: String) -> String {
    s.replace("channelCfg 15 5 0", "channelCfg 15 7 0")
        .replace("frameCfg 0 1 ", "frameCfg 0 2 ")
        .replace(
            "chirpCfg 1 1 0 0 0 0 0 4",
            "chirpCfg 1 1 0 0 0 0 0 4\nchirpCfg 2 2 0 0 0 0 0 2",
        )
}

fn set_line(s: String, command: &str, line: &str) -> String {
    awr1843::cfg::replace_command(&s, command, line).expect("the .cfg has the command")
}

#[test]
fn firmware_frames_of_every_variant_are_accepted_and_corruptions_still_caught() {
    let range_bias = |s: String| {
        set_line(
            s,
            "compRangeBiasAndRxChanPhase",
            "compRangeBiasAndRxChanPhase 0.05 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0",
        )
    };
    let extended = |s: String| set_line(s, "extendedMaxVelocity", "extendedMaxVelocity -1 1");
    let variants: Vec<(&str, Quantisation, i32)> = vec![
        ("radar.cfg", variant(|s| s), 1),
        ("3 TX", variant(three_tx), 1),
        ("range bias", variant(range_bias), 1),
        ("extendedMaxVelocity", variant(extended), 2),
        (
            "3 TX + bias + extended",
            variant(|s| extended(range_bias(three_tx(s)))),
            3,
        ),
    ];
    for (name, q, hypotheses) in &variants {
        assert_eq!(q.extended_max_velocity, *hypotheses > 1, "{name}");
        for duplicate in [false, true] {
            let bytes = firmware_frame(q, *hypotheses, duplicate);
            let f = awr1843::FrameView::parse(&bytes, 1 << 16).expect("framing");
            assert!(f.num_points() > 10, "{name}");
            if let Err(e) = f.check_integrity(q) {
                panic!("{name} (two points per cell {duplicate}): {e}");
            }
            // Snapping keeps every real point (z is not snapped: Wz is continuous).
            for (a, b) in f.detections().zip(f.canonical_detections(q)) {
                for (u, v) in [(a.x_m, b.x_m), (a.y_m, b.y_m), (a.z_m, b.z_m)] {
                    assert!((u - v).abs() < 1e-4, "{name}: {a:?} -> {b:?}");
                }
                assert!((a.doppler_mps - b.doppler_mps).abs() < 1e-4, "{name}");
            }
        }
        // Corruptions: a flipped byte in each float of each point is caught unless it moves the value by
        // less than 0.1 mm.
        let bytes = firmware_frame(q, *hypotheses, false);
        let n = awr1843::FrameView::parse(&bytes, 1 << 16)
            .expect("framing")
            .num_points();
        let (mut caught, mut harmless) = (0, 0);
        for point in 0..n {
            for field in 0..4 {
                for byte in 1..4 {
                    let at = 48 + point * 16 + field * 4 + byte;
                    let mut b = bytes.clone();
                    b[at] ^= 0x5A;
                    let word = at - byte;
                    let f32_at =
                        |v: &[u8]| f32::from_le_bytes([v[word], v[word + 1], v[word + 2], v[word + 3]]);
                    let change = (f64::from(f32_at(&b)) - f64::from(f32_at(&bytes))).abs();
                    let f = awr1843::FrameView::parse(&b, 1 << 16).expect("framing");
                    match f.check_integrity(q) {
                        Err(_) => caught += 1,
                        Ok(()) => {
                            // z with elevation is continuous: only the range check sees it, through
                            // `Wz · Δz`, so a few millimetres at a small elevation pass (inherent: the
                            // firmware does not quantise Wz).
                            let bound = if field == 2 && q.elevation { 5e-3 } else { 1e-4 };
                            assert!(
                                change < bound || field == 3,
                                "{name}: point {point} field {field} byte {byte}: {change} passed"
                            );
                            harmless += 1;
                        }
                    }
                }
            }
        }
        assert!(
            caught > 4 * harmless,
            "{name}: caught {caught}, passed {harmless}"
        );
    }
}

#[test]
fn the_grids_of_a_2_tx_cfg_reject_a_3_tx_board_and_those_without_bias_a_biased_board() {
    let plain = variant(|s| s);
    let q3 = variant(three_tx);
    let bytes = firmware_frame(&q3, 1, false);
    let f = awr1843::FrameView::parse(&bytes, 1 << 16).expect("framing");
    let e = f.check_integrity(&plain).expect_err("z where the .cfg has none");
    assert_eq!(e.check(), awr1843::IntegrityCheck::Elevation, "{e}");
    let biased = variant(|s| {
        set_line(
            s,
            "compRangeBiasAndRxChanPhase",
            "compRangeBiasAndRxChanPhase 0.05 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0",
        )
    });
    let bytes = firmware_frame(&biased, 1, false);
    let f = awr1843::FrameView::parse(&bytes, 1 << 16).expect("framing");
    assert!(f.check_integrity(&biased).is_ok());
    let e = f.check_integrity(&plain).expect_err("off the unbiased grid");
    assert_eq!(e.check(), awr1843::IntegrityCheck::Range, "{e}");
    // extendedMaxVelocity: |v| up to numTx × the unambiguous maximum, and no further.
    let ext = variant(|s| set_line(s, "extendedMaxVelocity", "extendedMaxVelocity -1 1"));
    assert!((ext.max_velocity_mps - 2.0 * plain.max_velocity_mps).abs() < 1e-9);
    // A narrower aoaFovCfg elevation rejects a point above it.
    let narrow = variant(|s| set_line(three_tx(s), "aoaFovCfg", "aoaFovCfg -1 -90 90 -10 10"));
    let bytes = firmware_frame(&narrow, 1, false);
    let f = awr1843::FrameView::parse(&bytes, 1 << 16).expect("framing");
    let e = f
        .check_integrity(&narrow)
        .expect_err("z / range 0.33 is above sin(10 deg)");
    assert_eq!(e.check(), awr1843::IntegrityCheck::Elevation, "{e}");
}

#[test]
fn the_shared_cfgs_give_the_firmware_variants() {
    let Some(dir) = shared() else { return };
    let q = quantisation(&dir.join("ti_sdk34_profile_3d.cfg"));
    assert!(q.elevation && q.multi_obj_beam_forming && !q.extended_max_velocity);
    assert_eq!(q.range_bias_m, 0.0);
    let thesis = quantisation(&dir.join("../thesis/1843_3d.cfg"));
    assert!(!thesis.elevation && thesis.multi_obj_beam_forming);
    for cfg in ["dynmer1.cfg", "xwr18xx_profile_2023_03_07T12_31_48_004.cfg"] {
        let q = quantisation(&dir.join(cfg));
        assert!(!q.elevation && !q.extended_max_velocity, "{cfg}");
        assert!(q.checks().iter().any(|c| c.contains("z exactly 0")), "{cfg}");
    }
    assert!(q.checks().iter().any(|c| c.starts_with("elevation (3 TX)")));
}

/// The xWR16xx demo runs its AoA on the DSP (`AoAProcDSP_XYZestimation`): the same arithmetic. Its capture
/// in `../shared` has no `.cfg`, so only what needs none is checked: 2 TX, so z is exactly 0, x / range on
/// the 64-bin grid with |k| < 32, and y > 0.
#[test]
fn the_xwr16xx_dsp_capture_follows_the_same_angle_arithmetic() {
    let Some(dir) = shared() else { return };
    let bytes =
        std::fs::read(dir.join("xwr16xx_processed_stream_2020_06_26T15_06_28_775.dat")).expect("read");
    let mut dec = FrameDecoder::new(DecoderConfig::default());
    let mut points = 0;
    dec.decode_all(&bytes, |f| {
        let Ok(f) = f else { return };
        for d in f.detections() {
            points += 1;
            let (x, y, z) = (f64::from(d.x_m), f64::from(d.y_m), f64::from(d.z_m));
            let r = (x * x + y * y + z * z).sqrt();
            let k = x / r * 32.0;
            assert_eq!(z, 0.0, "{d:?}");
            assert!(y > 0.0, "{d:?}");
            assert!(
                (k - k.round()).abs() < 5e-4 && k.round().abs() < 32.0,
                "{d:?}: k {k}"
            );
        }
    });
    assert_eq!(points, 397);
}
