//! Any text: the `.cfg` parser, the parameter derivation and the board emulator never panic.
#![no_main]

use awr1843::emulator::CliEmulator;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(cfg) = awr1843::cfg::parse(&text) {
        if let Ok(p) = cfg.params() {
            let _ = p.to_string();
        }
    }
    let mut board = CliEmulator::with_firmware(awr1843::emulator::Firmware::SDK_3_1);
    let out = board.feed(data);
    assert!(out.len() >= data.len());
    let _ = board.params();
});
