//! The response parser is total: any bytes give a response (whose re-encoding is the bytes it used) or an
//! error, never a panic or an out-of-bounds length.
#![no_main]

use bno055::protocol::{encode_data_response, encode_status_response, parse_response, ParseError, Response};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    match parse_response(data) {
        Ok((response, used)) => {
            assert!(used <= data.len());
            let mut again = Vec::new();
            match response {
                Response::Data(d) => {
                    assert!(!d.is_empty() && d.len() <= 128);
                    encode_data_response(d, &mut again).expect("parsed data re-encodes");
                }
                Response::Status(s) => encode_status_response(s, &mut again),
            }
            assert_eq!(&again[..], &data[..used]);
        }
        Err(ParseError::Incomplete { needed }) => assert!(needed >= 1 && needed <= 130),
        Err(_) => {}
    }
});
