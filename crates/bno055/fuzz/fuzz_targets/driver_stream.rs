//! Whatever bytes come back from the "chip", the driver returns a sample or an error: no panic, no hang.
//! The input is cut into replies: each request releases the next `input[k] % 64` bytes.
#![no_main]

use std::io::{self, Read, Write};

use bno055::{Bno055, ManualClock};
use libfuzzer_sys::fuzz_target;

struct Replay<'a> {
    rest: &'a [u8],
    pending: &'a [u8],
}

impl Read for Replay<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.pending.is_empty() {
            return Err(io::ErrorKind::TimedOut.into());
        }
        // At most 3 bytes at a time so frames straddle reads.
        let n = buf.len().min(self.pending.len()).min(3);
        buf[..n].copy_from_slice(&self.pending[..n]);
        self.pending = &self.pending[n..];
        Ok(n)
    }
}

impl Write for Replay<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        // The second paced piece of a request ([reg, len]) completes it: release the next reply.
        if buf.first() != Some(&0xAA) {
            if let Some((&len, rest)) = self.rest.split_first() {
                let n = usize::from(len % 64).min(rest.len());
                self.pending = &rest[..n];
                self.rest = &rest[n..];
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fuzz_target!(|data: &[u8]| {
    let clock = ManualClock::new(0);
    let mut imu = Bno055::new(Replay { rest: data, pending: &[] }, clock);
    for _ in 0..4 {
        let _ = imu.read_sample();
    }
});
