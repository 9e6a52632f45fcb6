//! The BNO055 UART wire protocol (datasheet BST-BNO055-DS000-14 §4.7, p.94; Linux `bno055_ser_core.c`).
//!
//! | direction        | bytes                                   |
//! |------------------|-----------------------------------------|
//! | write request    | `0xAA 0x00 <reg> <len> <data[len]>`     |
//! | write response   | `0xEE <status>` (`0x01` = write success) |
//! | read request     | `0xAA 0x01 <reg> <len>`                 |
//! | read success     | `0xBB <len> <data[len]>`                |
//! | read failure     | `0xEE <status>`                         |
//!
//! `len` is 1..=128 ([`MAX_LEN`]). Registers live on two pages selected by writing `PAGE_ID` (0x07).
//!
//! Everything here is pure: [`parse_response`] and [`parse_request`] are functions over byte slices that never
//! panic, whatever the input (held by property tests and the `parse_response` fuzz target), and the
//! `encode_*` functions write exactly what the parsers read.

use thiserror::Error;

/// First byte of every request.
pub const START_REQUEST: u8 = 0xAA;
/// Second byte of a write request.
pub const OP_WRITE: u8 = 0x00;
/// Second byte of a read request.
pub const OP_READ: u8 = 0x01;
/// First byte of a successful read response.
pub const START_READ_OK: u8 = 0xBB;
/// First byte of a status response (write acknowledge or read failure).
pub const START_STATUS: u8 = 0xEE;
/// "The maximum length support for read and write is 128 Byte" (datasheet p.94).
pub const MAX_LEN: usize = 128;
/// Longest request on the wire: 4 header bytes and 128 data bytes.
pub const MAX_REQUEST_LEN: usize = 4 + MAX_LEN;
/// Longest response on the wire: 2 header bytes and 128 data bytes.
pub const MAX_RESPONSE_LEN: usize = 2 + MAX_LEN;

/// A register page (PAGE_ID, register 0x07 on both pages).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Page {
    /// Data, status, configuration and calibration registers.
    Zero = 0,
    /// Sensor configuration, interrupts, unique id.
    One = 1,
}

impl Page {
    /// The page selected by a PAGE_ID value (only bit 0 is meaningful; values above 1 are refused).
    pub fn from_id(id: u8) -> Option<Page> {
        match id {
            0 => Some(Page::Zero),
            1 => Some(Page::One),
            _ => None,
        }
    }
}

/// The status byte after `0xEE` (datasheet p.94). Unknown values are kept, not refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Status {
    /// 0x01 WRITE_SUCCESS.
    WriteSuccess,
    /// 0x02 READ_FAIL.
    ReadFail,
    /// 0x03 WRITE_FAIL (the kernel driver merges it with 0x02).
    WriteFail,
    /// 0x04 REGMAP_INVALID_ADDRESS: reserved or out-of-map register.
    InvalidAddress,
    /// 0x05 REGMAP_WRITE_DISABLED: write to a read-only register.
    WriteDisabled,
    /// 0x06 WRONG_START_BYTE: the chip did not see 0xAA first.
    WrongStartByte,
    /// 0x07 BUS_OVER_RUN_ERROR: "not able to clear the receive buffer in time" (fusion MCU busy).
    BusOverRun,
    /// 0x08 MAX_LENGTH_ERROR: length above 128.
    MaxLength,
    /// 0x09 MIN_LENGTH_ERROR: length 0.
    MinLength,
    /// 0x0A RECEIVE_CHARACTER_TIMEOUT: more than 30 ms between two request bytes (kernel comment).
    ReceiveCharacterTimeout,
    /// Any other value.
    Unknown(u8),
}

impl Status {
    /// Decodes a status byte.
    pub fn from_byte(b: u8) -> Status {
        match b {
            0x01 => Status::WriteSuccess,
            0x02 => Status::ReadFail,
            0x03 => Status::WriteFail,
            0x04 => Status::InvalidAddress,
            0x05 => Status::WriteDisabled,
            0x06 => Status::WrongStartByte,
            0x07 => Status::BusOverRun,
            0x08 => Status::MaxLength,
            0x09 => Status::MinLength,
            0x0A => Status::ReceiveCharacterTimeout,
            other => Status::Unknown(other),
        }
    }

    /// The status byte.
    pub fn to_byte(self) -> u8 {
        match self {
            Status::WriteSuccess => 0x01,
            Status::ReadFail => 0x02,
            Status::WriteFail => 0x03,
            Status::InvalidAddress => 0x04,
            Status::WriteDisabled => 0x05,
            Status::WrongStartByte => 0x06,
            Status::BusOverRun => 0x07,
            Status::MaxLength => 0x08,
            Status::MinLength => 0x09,
            Status::ReceiveCharacterTimeout => 0x0A,
            Status::Unknown(b) => b,
        }
    }

    /// Whether sending the same request again may succeed.
    ///
    /// Transient conditions (the chip was busy, a byte was lost or garbled on the line) are retryable; a
    /// request the register map refuses (bad address, read-only register, bad length) fails the same way
    /// every time and is not. The kernel retries every error status; we keep the deterministic ones apart so
    /// that a programming error is reported at once instead of after five paced attempts.
    pub fn is_retryable(self) -> bool {
        matches!(
            self,
            Status::ReadFail
                | Status::WriteFail
                | Status::WrongStartByte
                | Status::BusOverRun
                | Status::ReceiveCharacterTimeout
        )
    }
}

impl core::fmt::Display for Status {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let name = match self {
            Status::WriteSuccess => "WRITE_SUCCESS",
            Status::ReadFail => "READ_FAIL",
            Status::WriteFail => "WRITE_FAIL",
            Status::InvalidAddress => "REGMAP_INVALID_ADDRESS",
            Status::WriteDisabled => "REGMAP_WRITE_DISABLED",
            Status::WrongStartByte => "WRONG_START_BYTE",
            Status::BusOverRun => "BUS_OVER_RUN_ERROR",
            Status::MaxLength => "MAX_LENGTH_ERROR",
            Status::MinLength => "MIN_LENGTH_ERROR",
            Status::ReceiveCharacterTimeout => "RECEIVE_CHARACTER_TIMEOUT",
            Status::Unknown(_) => "unknown status",
        };
        write!(f, "{name} (0x{:02X})", self.to_byte())
    }
}

/// A parsed response, borrowing its data from the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response<'a> {
    /// `0xBB len data`: the register bytes.
    Data(&'a [u8]),
    /// `0xEE status`.
    Status(Status),
}

/// Why bytes are not (yet) a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ParseError {
    /// The input is a valid prefix; `needed` more bytes complete the frame.
    #[error("incomplete response: {needed} more byte(s) needed")]
    Incomplete {
        /// Bytes still missing.
        needed: usize,
    },
    /// The first byte is neither 0xBB nor 0xEE: the stream lost sync.
    #[error("response start byte 0x{0:02X} is neither 0xBB nor 0xEE")]
    BadStartByte(u8),
    /// `0xBB 0x00`: a read response cannot carry zero bytes.
    #[error("read response length byte is 0")]
    ZeroLength,
    /// `0xBB len` with len above 128.
    #[error("read response length {0} exceeds the 128-byte limit")]
    LengthTooLarge(u8),
}

/// Parses one response from the start of `bytes`; returns it and the number of bytes it used.
///
/// Pure and total: never panics, never reads past `bytes`. Bytes after the frame are left alone.
pub fn parse_response(bytes: &[u8]) -> Result<(Response<'_>, usize), ParseError> {
    let Some((&start, rest)) = bytes.split_first() else {
        return Err(ParseError::Incomplete { needed: 2 });
    };
    match start {
        START_STATUS => match rest.first() {
            Some(&s) => Ok((Response::Status(Status::from_byte(s)), 2)),
            None => Err(ParseError::Incomplete { needed: 1 }),
        },
        START_READ_OK => {
            let Some(&len_byte) = rest.first() else {
                return Err(ParseError::Incomplete { needed: 1 });
            };
            let len = usize::from(len_byte);
            if len == 0 {
                return Err(ParseError::ZeroLength);
            }
            if len > MAX_LEN {
                return Err(ParseError::LengthTooLarge(len_byte));
            }
            match bytes.get(2..2 + len) {
                Some(data) => Ok((Response::Data(data), 2 + len)),
                None => Err(ParseError::Incomplete {
                    needed: 2 + len - bytes.len(),
                }),
            }
        }
        other => Err(ParseError::BadStartByte(other)),
    }
}

/// Writes `0xBB len data` into `out`. Fails if `data` is empty or longer than 128 bytes.
pub fn encode_data_response(data: &[u8], out: &mut Vec<u8>) -> Result<(), RequestError> {
    let len = check_len(data.len())?;
    out.push(START_READ_OK);
    out.push(len);
    out.extend_from_slice(data);
    Ok(())
}

/// Writes `0xEE status` into `out`.
pub fn encode_status_response(status: Status, out: &mut Vec<u8>) {
    out.push(START_STATUS);
    out.push(status.to_byte());
}

/// A request the driver refuses to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RequestError {
    /// Zero-length transfers do not exist on the BNO055 (status 0x09 MIN_LENGTH_ERROR).
    #[error("transfer length 0 is below the minimum of 1")]
    Empty,
    /// Above 128 bytes (status 0x08 MAX_LENGTH_ERROR).
    #[error("transfer length {0} exceeds the 128-byte limit")]
    TooLong(usize),
    /// The range `reg..reg+len` runs past register 0x7F.
    #[error("register range 0x{reg:02X}+{len} runs past 0x7F")]
    PastEndOfMap {
        /// First register.
        reg: u8,
        /// Length.
        len: usize,
    },
}

fn check_len(len: usize) -> Result<u8, RequestError> {
    if len == 0 {
        return Err(RequestError::Empty);
    }
    u8::try_from(len)
        .ok()
        .filter(|&l| usize::from(l) <= MAX_LEN)
        .ok_or(RequestError::TooLong(len))
}

fn check_range(reg: u8, len: usize) -> Result<u8, RequestError> {
    let l = check_len(len)?;
    if usize::from(reg) + len > 0x80 {
        return Err(RequestError::PastEndOfMap { reg, len });
    }
    Ok(l)
}

/// The 4 bytes of a read request for `len` registers from `reg`.
pub fn encode_read(reg: u8, len: usize) -> Result<[u8; 4], RequestError> {
    let l = check_range(reg, len)?;
    Ok([START_REQUEST, OP_READ, reg, l])
}

/// A write request for `data` at `reg` (4 header bytes and the data), appended to `out`.
pub fn encode_write(reg: u8, data: &[u8], out: &mut Vec<u8>) -> Result<(), RequestError> {
    let l = check_range(reg, data.len())?;
    out.extend_from_slice(&[START_REQUEST, OP_WRITE, reg, l]);
    out.extend_from_slice(data);
    Ok(())
}

/// A parsed request (what the chip, and so the emulator, receives).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request<'a> {
    /// Read `len` registers from `reg`.
    Read {
        /// First register.
        reg: u8,
        /// Number of registers, 1..=128.
        len: u8,
    },
    /// Write `data` from `reg`.
    Write {
        /// First register.
        reg: u8,
        /// Register values.
        data: &'a [u8],
    },
}

/// Why bytes are not (yet) a request; each maps onto the status the chip answers with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RequestParseError {
    /// A valid prefix; `needed` more bytes complete it.
    #[error("incomplete request: {needed} more byte(s) needed")]
    Incomplete {
        /// Bytes still missing.
        needed: usize,
    },
    /// First byte not 0xAA, or second byte neither 0x00 nor 0x01 (chip answers 0x06).
    #[error("request byte {index} is 0x{byte:02X}, not a valid start/operation byte")]
    WrongStartByte {
        /// 0 (start) or 1 (operation).
        index: usize,
        /// The byte seen.
        byte: u8,
    },
    /// Length byte 0 (chip answers 0x09).
    #[error("request length 0")]
    MinLength,
    /// Length byte above 128 (chip answers 0x08).
    #[error("request length {0} above 128")]
    MaxLength(u8),
}

impl RequestParseError {
    /// The status the chip answers this error with, or `None` while the request is incomplete.
    pub fn status(self) -> Option<Status> {
        match self {
            RequestParseError::Incomplete { .. } => None,
            RequestParseError::WrongStartByte { .. } => Some(Status::WrongStartByte),
            RequestParseError::MinLength => Some(Status::MinLength),
            RequestParseError::MaxLength(_) => Some(Status::MaxLength),
        }
    }
}

/// Parses one request from the start of `bytes`; returns it and the bytes it used. Pure and total.
pub fn parse_request(bytes: &[u8]) -> Result<(Request<'_>, usize), RequestParseError> {
    let incomplete = |have: usize, want: usize| RequestParseError::Incomplete {
        needed: want.saturating_sub(have),
    };
    match bytes.first() {
        None => return Err(incomplete(0, 4)),
        Some(&START_REQUEST) => {}
        Some(&byte) => return Err(RequestParseError::WrongStartByte { index: 0, byte }),
    }
    let op = match bytes.get(1) {
        None => return Err(incomplete(bytes.len(), 4)),
        Some(&op @ (OP_READ | OP_WRITE)) => op,
        Some(&byte) => return Err(RequestParseError::WrongStartByte { index: 1, byte }),
    };
    let (Some(&reg), Some(&len)) = (bytes.get(2), bytes.get(3)) else {
        return Err(incomplete(bytes.len(), 4));
    };
    if len == 0 {
        return Err(RequestParseError::MinLength);
    }
    if usize::from(len) > MAX_LEN {
        return Err(RequestParseError::MaxLength(len));
    }
    if op == OP_READ {
        return Ok((Request::Read { reg, len }, 4));
    }
    let end = 4 + usize::from(len);
    match bytes.get(4..end) {
        Some(data) => Ok((Request::Write { reg, data }, end)),
        None => Err(incomplete(bytes.len(), end)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn every_status_code_round_trips() {
        for b in 0u8..=255 {
            assert_eq!(Status::from_byte(b).to_byte(), b);
        }
        assert_eq!(Status::from_byte(0x07), Status::BusOverRun);
        assert!(Status::BusOverRun.is_retryable());
        assert!(!Status::WriteDisabled.is_retryable());
        assert!(!Status::InvalidAddress.is_retryable());
        assert!(!Status::WriteSuccess.is_retryable());
    }

    #[test]
    fn read_response_with_trailing_bytes() {
        let bytes = [0xBB, 2, 0x10, 0x20, 0xEE];
        assert_eq!(parse_response(&bytes), Ok((Response::Data(&[0x10, 0x20]), 4)));
    }

    #[test]
    fn incomplete_and_bad_responses() {
        assert_eq!(parse_response(&[]), Err(ParseError::Incomplete { needed: 2 }));
        assert_eq!(parse_response(&[0xBB]), Err(ParseError::Incomplete { needed: 1 }));
        assert_eq!(
            parse_response(&[0xBB, 3, 1]),
            Err(ParseError::Incomplete { needed: 2 })
        );
        assert_eq!(parse_response(&[0xBB, 0]), Err(ParseError::ZeroLength));
        assert_eq!(parse_response(&[0xBB, 129]), Err(ParseError::LengthTooLarge(129)));
        assert_eq!(parse_response(&[0x42, 1]), Err(ParseError::BadStartByte(0x42)));
        assert_eq!(
            parse_response(&[0xEE, 0x07]),
            Ok((Response::Status(Status::BusOverRun), 2))
        );
    }

    #[test]
    fn the_128_byte_limit() {
        assert!(encode_read(0, 128).is_ok());
        assert_eq!(encode_read(0, 129), Err(RequestError::TooLong(129)));
        assert_eq!(encode_read(0, 0), Err(RequestError::Empty));
        assert_eq!(
            encode_read(0x7F, 2),
            Err(RequestError::PastEndOfMap { reg: 0x7F, len: 2 })
        );
        assert_eq!(
            parse_request(&[0xAA, 0x01, 0, 129]),
            Err(RequestParseError::MaxLength(129))
        );
        assert_eq!(
            parse_request(&[0xAA, 0x01, 0, 0]),
            Err(RequestParseError::MinLength)
        );
    }

    #[test]
    fn requests_round_trip() {
        let mut w = Vec::new();
        encode_write(0x3D, &[0x0C], &mut w).unwrap();
        assert_eq!(w, [0xAA, 0x00, 0x3D, 0x01, 0x0C]);
        assert_eq!(
            parse_request(&w),
            Ok((
                Request::Write {
                    reg: 0x3D,
                    data: &[0x0C]
                },
                5
            ))
        );
        let r = encode_read(0x14, 34).unwrap();
        assert_eq!(parse_request(&r), Ok((Request::Read { reg: 0x14, len: 34 }, 4)));
        assert_eq!(
            parse_request(&w[..4]),
            Err(RequestParseError::Incomplete { needed: 1 })
        );
    }

    proptest! {
        #[test]
        fn parse_response_is_total(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            match parse_response(&bytes) {
                Ok((_, used)) => prop_assert!(used <= bytes.len()),
                Err(ParseError::Incomplete { needed }) => prop_assert!(needed >= 1),
                Err(_) => {}
            }
        }

        #[test]
        fn data_responses_round_trip(data in proptest::collection::vec(any::<u8>(), 1..=128)) {
            let mut out = Vec::new();
            encode_data_response(&data, &mut out).unwrap();
            prop_assert_eq!(parse_response(&out), Ok((Response::Data(&data), data.len() + 2)));
            for cut in 0..out.len() {
                let is_incomplete = matches!(parse_response(&out[..cut]), Err(ParseError::Incomplete { .. }));
                prop_assert!(is_incomplete);
            }
        }

        #[test]
        fn parse_request_is_total(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            if let Ok((_, used)) = parse_request(&bytes) {
                prop_assert!(used <= bytes.len());
            }
        }
    }
}
