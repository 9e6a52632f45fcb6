//! Any bytes in any chunking: the decoder never panics, accounts for every byte, and every accepted
//! frame re-encodes to the same bytes (padding aside).
#![no_main]

use awr1843::{DecoderConfig, FrameDecoder};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, data)) = data.split_first() else { return };
    let chunk = usize::from(chunk).max(1);
    let mut dec = FrameDecoder::new(DecoderConfig { max_packet_len: 2048 });
    let mut accepted_bytes = 0u64;
    for c in data.chunks(chunk) {
        dec.decode_all(c, |r| {
            let Ok(view) = r else { return };
            let packet = view.as_bytes();
            accepted_bytes += packet.len() as u64;
            let _ = view.detections().map(|d| d.range_m).sum::<f32>();
            let _ = (view.stats(), view.temperature(), view.range_profile().count());
            let frame = view.to_frame();
            let again = frame.to_bytes();
            assert_eq!(again.len(), packet.len());
            let used = 40 + view.tlvs().map(|(_, p)| 8 + p.len()).sum::<usize>();
            assert_eq!(again[..used], packet[..used]);
        });
    }
    dec.finish();
    let st = dec.stats();
    assert_eq!(st.bytes_in, data.len() as u64);
    assert_eq!(st.bytes_skipped + accepted_bytes, st.bytes_in);
});
