//! Real captures from real boards (`../shared/fixtures/awr1843`, see its SOURCES.md).

use std::path::{Path, PathBuf};

use awr1843::{DecoderConfig, FrameDecoder, TlvType};

fn fixtures() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures");
    if p.is_dir() {
        Some(p)
    } else {
        println!("SKIPPED: ../shared not found");
        None
    }
}

#[derive(Debug, Default)]
struct Summary {
    frames: usize,
    points: usize,
    max_points: usize,
    zero_object_frames: usize,
    zero_len_tlv1_no_tlv7: usize,
    frame_numbers: Vec<u32>,
    tlv_orders: Vec<Vec<u32>>,
    errors: Vec<String>,
}

fn decode_file(path: &Path, chunk: usize) -> (Summary, awr1843::DecoderStats) {
    let bytes = std::fs::read(path).unwrap();
    let mut dec = FrameDecoder::new(DecoderConfig::default());
    let mut s = Summary::default();
    for c in bytes.chunks(chunk) {
        dec.decode_all(c, |r| match r {
            Ok(f) => {
                s.frames += 1;
                let n = f.detections().count();
                s.points += n;
                s.max_points = s.max_points.max(n);
                if f.header().num_detected_obj == 0 {
                    s.zero_object_frames += 1;
                    if f.tlv(TlvType::DetectedPoints) == Some(&[][..]) && !f.has_side_info() {
                        s.zero_len_tlv1_no_tlv7 += 1;
                    }
                }
                s.frame_numbers.push(f.frame_number());
                let order: Vec<u32> = f.tlv_types().map(u32::from).collect();
                if !s.tlv_orders.contains(&order) {
                    s.tlv_orders.push(order);
                }
            }
            Err(e) => s.errors.push(e.to_string()),
        });
    }
    dec.finish();
    (s, *dec.stats())
}

/// (file, complete frames, truncated at the end)
const CAPTURES: &[(&str, usize, bool)] = &[
    (
        "xwr18xx_processed_stream_2023_03_07T13_00_32_465_officeTest.dat",
        30,
        true,
    ),
    ("AWR1843_captured.dat", 196, false),
    (
        "BROKEN_xwr18xx_processed_stream_2023_03_07T12_33_18_296_DirectWalk15m.dat",
        440,
        true,
    ),
    ("dynmer1.dat", 199, true),
    ("xwr18xx_processed_stream_2023_01_28T22_42_35_216.dat", 100, false),
    ("xwr16xx_processed_stream_2020_06_26T15_06_28_775.dat", 101, false),
];

#[test]
fn every_real_capture_decodes_with_the_documented_frame_count_in_any_chunking() {
    let Some(dir) = fixtures() else { return };
    for &(name, frames, _) in CAPTURES {
        for chunk in [1, 7, 64, 1000, 1 << 20] {
            let (s, st) = decode_file(&dir.join("awr1843").join(name), chunk);
            assert_eq!(s.frames, frames, "{name} chunk {chunk}");
            assert!(s.errors.is_empty(), "{name}: {:?}", s.errors);
            assert_eq!(
                st.frames_rejected.total() - st.frames_rejected.truncated_at_end,
                0,
                "{name}"
            );
            assert!(st.frames_rejected.truncated_at_end <= 1, "{name}");
            assert_eq!(st.frame_gaps, 0, "{name}");
            assert_eq!(st.frames_accepted as usize, frames);
        }
    }
}

#[test]
fn office_capture_has_frames_143_to_172_with_tlvs_1_7_2_6_9() {
    let Some(dir) = fixtures() else { return };
    let (s, st) = decode_file(&dir.join("awr1843").join(CAPTURES[0].0), 4096);
    assert_eq!(s.frame_numbers.first(), Some(&143));
    assert_eq!(s.frame_numbers.last(), Some(&172));
    assert!(s.max_points <= 3);
    assert!(s.tlv_orders.contains(&vec![1, 7, 2, 6, 9]));
    assert_eq!(
        st.frames_rejected.truncated_at_end, 1,
        "the 31st frame is cut at the end of the file"
    );
}

#[test]
fn zero_object_frames_carry_a_zero_length_tlv1_and_no_tlv7() {
    let Some(dir) = fixtures() else { return };
    let (s, _) = decode_file(&dir.join("awr1843").join(CAPTURES[2].0), 4096);
    assert_eq!(s.zero_object_frames, 196);
    assert_eq!(s.zero_len_tlv1_no_tlv7, 196);
    let (s, _) = decode_file(&dir.join("awr1843").join(CAPTURES[4].0), 4096);
    assert_eq!(s.zero_len_tlv1_no_tlv7, 33);
    assert!(
        s.tlv_orders
            .iter()
            .all(|o| o.iter().all(|t| [1, 7, 2].contains(t)))
    );
}

#[test]
fn capture_starting_mid_frame_skips_the_partial_frame() {
    let Some(dir) = fixtures() else { return };
    let (_, st) = decode_file(&dir.join("awr1843").join("AWR1843_captured.dat"), 4096);
    let bytes = std::fs::read(dir.join("awr1843").join("AWR1843_captured.dat")).unwrap();
    assert_eq!(awr1843::wire::find_magic(&bytes), Some(888));
    assert_eq!(st.bytes_skipped, 888);
    let (s, _) = decode_file(&dir.join("awr1843").join("AWR1843_captured.dat"), 4096);
    assert!(
        s.tlv_orders.contains(&vec![1, 7, 2, 3, 6, 9]),
        "the noise-profile capture: {:?}",
        s.tlv_orders
    );
    let (s, _) = decode_file(&dir.join("awr1843").join("dynmer1.dat"), 4096);
    assert_eq!(s.max_points, 178);
}

#[test]
fn people_counting_packets_share_the_magic_and_are_rejected_as_such() {
    let Some(dir) = fixtures() else { return };
    let (s, st) = decode_file(&dir.join("awr1843").join("people_counting_xwr68xx.dat"), 4096);
    assert_eq!(s.frames, 0);
    assert_eq!(st.frames_rejected.people_counting, 382);
    assert_eq!(st.frames_rejected.total(), 382);
    assert!(s.errors[0].contains("people-counting"), "{}", s.errors[0]);
}

#[test]
fn xwr16xx_capture_matches_the_repository_csv_field_by_field() {
    let Some(dir) = fixtures() else { return };
    let csv = std::fs::read_to_string(dir.join("awr1843/tlv_TI_demo_mmw.csv")).unwrap();
    // Frame Seq, Obj_index, x, y, z, velocity, snr, noise
    let mut want = Vec::new();
    for line in csv.lines().skip(1) {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        want.push((
            f[0].parse::<u32>().unwrap(),
            num(2),
            num(3),
            num(4),
            num(5),
            num(6),
            num(7),
        ));
    }
    assert_eq!(want.len(), 397);
    let bytes = std::fs::read(dir.join("awr1843").join(CAPTURES[5].0)).unwrap();
    let mut dec = FrameDecoder::new(DecoderConfig::default());
    let mut got = Vec::new();
    dec.decode_all(&bytes, |r| {
        let f = r.unwrap();
        assert_eq!(f.header().platform, 0xA1642);
        for d in f.detections() {
            got.push((f.frame_number(), d));
        }
    });
    assert_eq!(got.len(), 397);
    for (i, ((fnum, x, y, z, v, snr, noise), (gnum, d))) in want.iter().zip(&got).enumerate() {
        assert_eq!(fnum, gnum, "point {i}");
        // The CSV prints 5 decimals.
        for (a, b, name) in [
            (*x, d.x_m, "x"),
            (*y, d.y_m, "y"),
            (*z, d.z_m, "z"),
            (*v, d.doppler_mps, "v"),
        ] {
            assert!(
                (a - f64::from(b)).abs() <= 0.5e-5 + 1e-7,
                "point {i} {name}: {a} vs {b}"
            );
        }
        assert!((snr / 10.0 - f64::from(d.snr_db)).abs() < 1e-4, "point {i} snr");
        assert!(
            (noise / 10.0 - f64::from(d.noise_db)).abs() < 1e-4,
            "point {i} noise"
        );
    }
}
