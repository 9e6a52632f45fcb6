//! The point-cloud grids hold on every real capture (so the integrity check never drops a good frame), and a
//! corrupted payload byte is caught.

use std::path::{Path, PathBuf};

use awr1843::{DecoderConfig, Frame, FrameDecoder, Point, Quantisation, SideInfo};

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
        dec.decode_all(&bytes, |f| {
            if let Ok(f) = f {
                frames += 1;
                points += f.num_points();
                if let Err(e) = f.check_integrity(&q) {
                    panic!("{dat} frame {}: {e}", f.frame_number());
                }
            }
        });
        assert!(frames > 0 && points > 0, "{dat}");
    }
}

fn on_grid_frame() -> (Vec<u8>, Quantisation) {
    let q = Quantisation {
        range_step_m: 0.04,
        doppler_step_mps: 0.125,
        max_range_m: 20.0,
        max_velocity_mps: 2.0,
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
