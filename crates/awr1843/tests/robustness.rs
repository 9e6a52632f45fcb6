//! Corrupt UART input: garbage, cut frames, flipped bits, absurd lengths. None panics, each is counted,
//! and the next good frame decodes. Plus the encode/decode round trip as a property.

use awr1843::frame::Padding;
use awr1843::wire::platform;
use awr1843::{Complex16, DecoderConfig, Frame, FrameDecoder, Point, SideInfo, Stats, Temperature, TlvRepr};
use proptest::prelude::*;

fn frame(n: u32, points: usize) -> Frame {
    let p: Vec<Point> = (0..points)
        .map(|i| Point {
            x_m: i as f32 * 0.1,
            y_m: 1.0 + i as f32,
            z_m: 0.05,
            doppler_mps: -0.25,
        })
        .collect();
    let s: Vec<SideInfo> = (0..points)
        .map(|i| SideInfo {
            snr_centi_db: 100 + i as i16,
            noise_centi_db: 600,
        })
        .collect();
    Frame::from_detections(n, &p, &s)
        .with_tlv(TlvRepr::RangeProfile(vec![1000; 64]))
        .with_tlv(TlvRepr::Stats(Stats {
            inter_frame_processing_time_us: 400,
            ..Stats::default()
        }))
        .with_tlv(TlvRepr::Temperature(Temperature {
            time_ms: n,
            rx_c: [40; 4],
            ..Temperature::default()
        }))
}

fn bytes(f: &Frame) -> Vec<u8> {
    let mut v = Vec::new();
    f.emit(&mut v, Padding::Garbage(f.frame_number));
    v
}

/// Decodes a stream, returning the accepted frames (owned) and the stats.
fn decode(stream: &[u8]) -> (Vec<Frame>, awr1843::DecoderStats) {
    let mut dec = FrameDecoder::new(DecoderConfig { max_packet_len: 4096 });
    let mut out = Vec::new();
    dec.decode_all(stream, |r| {
        if let Ok(f) = r {
            out.push(f.to_frame());
        }
    });
    (out, *dec.stats())
}

#[test]
fn garbage_between_frames_is_skipped_and_counted() {
    let mut s = vec![0xFFu8; 16]; // configDataPort ack-ping
    s.extend(bytes(&frame(1, 2)));
    s.extend([0x02, 0x01, 0x04, 0x03, 0x55, 0x66]); // partial magic word
    s.extend(bytes(&frame(2, 0)));
    let (frames, st) = decode(&s);
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1], frame(2, 0));
    assert_eq!(st.bytes_skipped, 16 + 6);
    assert_eq!(st.frames_rejected.total(), 0);
}

#[test]
fn a_frame_cut_at_every_byte_offset_is_rejected_and_the_next_frame_decodes() {
    let first = bytes(&frame(10, 3));
    let next = frame(11, 1);
    for cut in 0..first.len() {
        let mut s = first[..cut].to_vec();
        s.extend(bytes(&next));
        let (frames, st) = decode(&s);
        assert_eq!(frames, vec![next.clone()], "cut at {cut}");
        assert_eq!(st.bytes_skipped as usize, cut, "cut at {cut}");
        assert!(st.frames_rejected.total() <= 1, "cut at {cut}");
        assert_eq!(
            st.frames_rejected.total() == 1,
            cut >= 8,
            "cut at {cut}: {:?}",
            st.frames_rejected
        );
    }
}

#[test]
fn flipped_bits_in_header_and_tlv_lengths_never_panic_and_the_next_frame_decodes() {
    let first = bytes(&frame(20, 3));
    let next = frame(21, 2);
    // Header fields (after the magic) and the first two TLV headers.
    let tlv2 = 40 + 8 + 48;
    let positions: Vec<usize> = (8..48).chain(tlv2..tlv2 + 8).collect();
    for &byte in &positions {
        for bit in 0..8 {
            let mut s = first.clone();
            s[byte] ^= 1 << bit;
            s.extend(bytes(&next));
            let (frames, st) = decode(&s);
            assert_eq!(frames.last(), Some(&next), "byte {byte} bit {bit}");
            let first_ok = frames.len() == 2;
            // Either the damaged frame was rejected (and counted), or the flip hit a field the format
            // cannot check (frame number, cycles, subframe, version minor) and it decoded.
            assert!(
                first_ok || st.frames_rejected.total() >= 1,
                "byte {byte} bit {bit}"
            );
            if !first_ok {
                assert!(
                    st.bytes_skipped >= first.len() as u64 - 8,
                    "byte {byte} bit {bit}: {st:?}"
                );
            }
        }
    }
}

#[test]
fn absurd_total_packet_len_is_rejected_at_once() {
    let mut s = bytes(&frame(30, 1));
    s[12..16].copy_from_slice(&0x7FFF_FFE0u32.to_le_bytes());
    s.extend(bytes(&frame(31, 1)));
    let mut dec = FrameDecoder::new(DecoderConfig { max_packet_len: 4096 });
    let mut errors = Vec::new();
    let mut ok = Vec::new();
    dec.decode_all(&s, |r| match r {
        Ok(f) => ok.push(f.frame_number()),
        Err(e) => errors.push(e.to_string()),
    });
    assert_eq!(ok, vec![31]);
    assert_eq!(dec.stats().frames_rejected.packet_length, 1);
    assert!(errors[0].contains("totalPacketLen"), "{errors:?}");
}

#[test]
fn a_length_longer_than_the_stream_resyncs_on_the_next_magic_word() {
    // totalPacketLen grows by 1024 (still valid): the next frame's magic shows inside the claimed packet.
    let mut s = bytes(&frame(40, 1));
    let len = u32::from_le_bytes(s[12..16].try_into().unwrap()) + 1024;
    s[12..16].copy_from_slice(&len.to_le_bytes());
    s.extend(bytes(&frame(41, 1)));
    let (frames, st) = decode(&s);
    assert_eq!(
        frames.iter().map(|f| f.frame_number).collect::<Vec<_>>(),
        vec![41]
    );
    assert_eq!(st.frames_rejected.cut, 1);
}

#[test]
fn sdk2_packets_are_rejected_as_legacy() {
    let mut f = frame(50, 0);
    f.version = 0x0201_0004;
    let mut dec = FrameDecoder::new(DecoderConfig::default());
    let mut errors = Vec::new();
    dec.decode_all(&f.to_bytes(), |r| {
        errors.push(r.map(|_| ()).unwrap_err().to_string())
    });
    assert!(errors[0].contains("SDK 2.x"), "{errors:?}");
    assert_eq!(dec.stats().frames_rejected.legacy_sdk, 1);
}

#[test]
fn frame_number_gaps_are_counted() {
    let mut s = Vec::new();
    for n in [1, 2, 5, 6, 10] {
        s.extend(bytes(&frame(n, 0)));
    }
    let (_, st) = decode(&s);
    assert_eq!((st.frame_gaps, st.frames_missing), (2, 5));
}

#[test]
fn tlv1_absent_and_tlv7_absent_are_valid() {
    let mut f = frame(60, 2);
    f.tlvs.retain(|t| !matches!(t, TlvRepr::SideInfo(_)));
    let (frames, _) = decode(&f.to_bytes());
    assert_eq!(frames, vec![f.clone()]);
    assert!(!frames[0].has_side_info());
    assert!(
        frames[0]
            .detections()
            .iter()
            .all(|d| d.snr_db == 0.0 && d.noise_db == 0.0)
    );
    // guiMonitor detectedObjects = 0: no TLV 1 but numDetectedObj still set.
    f.tlvs.retain(|t| !matches!(t, TlvRepr::DetectedPoints(_)));
    let (frames, _) = decode(&f.to_bytes());
    assert_eq!(frames, vec![f]);
}

#[test]
fn unknown_tlv_types_pass_through_raw() {
    let f = frame(70, 1).with_tlv(TlvRepr::Unknown {
        tlv_type: 1020,
        payload: vec![1, 2, 3, 4, 5],
    });
    let (frames, _) = decode(&f.to_bytes());
    assert_eq!(frames, vec![f]);
}

#[test]
fn memory_stays_bounded_by_max_packet_len() {
    let mut dec = FrameDecoder::new(DecoderConfig { max_packet_len: 1024 });
    let junk = vec![0x02u8; 100_000];
    dec.decode_all(&junk, |_| {});
    assert!(dec.pending_bytes() <= 1024);
    assert!(dec.stats().bytes_skipped >= 100_000 - 1024);
}

fn finite() -> impl Strategy<Value = f32> {
    -100.0f32..100.0
}

fn arb_tlv() -> impl Strategy<Value = TlvRepr> {
    let cplx = (any::<i16>(), any::<i16>()).prop_map(|(imag, real)| Complex16 { imag, real });
    prop_oneof![
        proptest::collection::vec(any::<u16>(), 0..64).prop_map(TlvRepr::RangeProfile),
        proptest::collection::vec(any::<u16>(), 0..64).prop_map(TlvRepr::NoiseProfile),
        proptest::collection::vec(cplx.clone(), 0..32).prop_map(TlvRepr::AzimuthStaticHeatMap),
        proptest::collection::vec(any::<u16>(), 0..64).prop_map(TlvRepr::RangeDopplerHeatMap),
        proptest::collection::vec(cplx, 0..32).prop_map(TlvRepr::AzimuthElevationStaticHeatMap),
        any::<[u32; 6]>().prop_map(|a| TlvRepr::Stats(Stats {
            inter_frame_processing_time_us: a[0],
            transmit_output_time_us: a[1],
            inter_frame_processing_margin_us: a[2],
            inter_chirp_processing_margin_us: a[3],
            active_frame_cpu_load_pct: a[4],
            inter_frame_cpu_load_pct: a[5],
        })),
        (any::<i32>(), any::<u32>(), any::<[i16; 10]>()).prop_map(|(v, t, a)| TlvRepr::Temperature(
            Temperature {
                report_valid: v,
                time_ms: t,
                rx_c: [a[0], a[1], a[2], a[3]],
                tx_c: [a[4], a[5], a[6]],
                pm_c: a[7],
                dig_c: [a[8], a[9]],
            }
        )),
        (10u32..5000, proptest::collection::vec(any::<u8>(), 0..40))
            .prop_map(|(tlv_type, payload)| TlvRepr::Unknown { tlv_type, payload }),
    ]
}

fn arb_frame() -> impl Strategy<Value = Frame> {
    let point = (finite(), finite(), finite(), finite()).prop_map(|(x_m, y_m, z_m, doppler_mps)| Point {
        x_m,
        y_m,
        z_m,
        doppler_mps,
    });
    let side = (any::<i16>(), any::<i16>()).prop_map(|(snr_centi_db, noise_centi_db)| SideInfo {
        snr_centi_db,
        noise_centi_db,
    });
    (
        proptest::collection::vec((point, side), 0..20),
        any::<bool>(),
        any::<bool>(),
        proptest::collection::vec(arb_tlv(), 0..7),
        any::<(u32, u32, u32)>(),
        prop_oneof![
            Just(platform::XWR18XX),
            Just(platform::XWR68XX),
            Just(platform::XWR16XX)
        ],
        0x0300_0000u32..0x0400_0000,
    )
        .prop_map(
            |(ps, with_points, with_side, extra, (frame_number, cycles, subframe), platform, version)| {
                let (points, sides): (Vec<Point>, Vec<SideInfo>) = ps.into_iter().unzip();
                let mut tlvs = Vec::new();
                if with_points {
                    tlvs.push(TlvRepr::DetectedPoints(points.clone()));
                }
                if with_side {
                    tlvs.push(TlvRepr::SideInfo(sides));
                }
                tlvs.extend(extra);
                Frame {
                    version,
                    platform,
                    frame_number,
                    time_cpu_cycles: cycles,
                    num_detected_obj: points.len() as u32,
                    subframe_number: subframe,
                    tlvs,
                }
            },
        )
}

proptest! {
    #[test]
    fn decode_of_encode_is_identity_for_any_frame(f in arb_frame(), seed in any::<u32>(), garbage in any::<bool>()) {
        let mut s = Vec::new();
        f.emit(&mut s, if garbage { Padding::Garbage(seed) } else { Padding::Zero });
        prop_assert_eq!(s.len() % 32, 0);
        prop_assert_eq!(s.len(), f.packet_len());
        let mut dec = FrameDecoder::new(DecoderConfig::default());
        let mut got = Vec::new();
        dec.decode_all(&s, |r| got.push(r.map(|v| v.to_frame())));
        prop_assert_eq!(got.len(), 1);
        prop_assert_eq!(got.pop().unwrap(), Ok(f));
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_are_accounted_for(data in proptest::collection::vec(any::<u8>(), 0..2000), chunk in 1usize..300) {
        let mut dec = FrameDecoder::new(DecoderConfig { max_packet_len: 512 });
        let mut accepted = 0u64;
        for c in data.chunks(chunk) {
            dec.decode_all(c, |r| if r.is_ok() { accepted += 1 });
        }
        dec.finish();
        prop_assert_eq!(dec.stats().bytes_in, data.len() as u64);
        prop_assert_eq!(dec.stats().frames_accepted, accepted);
    }
}
