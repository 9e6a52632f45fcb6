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
