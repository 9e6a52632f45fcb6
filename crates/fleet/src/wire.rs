//! The wire format of the fleet's messages, and their validation.
//!
//! Every message is `"RMF1"`, a kind byte, the sender's robot id (length byte + UTF-8), a sequence number
//! and a stamp (u64 each), the payload, and a CRC-32 (IEEE) of everything before it; little-endian
//! throughout. A map payload is a flags byte (bit 0: a full snapshot), the cell size (f64, m), the tile
//! count (u32), and per tile its indices (2 x i32), a 512-byte mask of observed cells and one i16 per
//! observed cell. A pose is x, y, yaw (3 x f64, the robot's map frame); diagnostics are UTF-8 JSON.
//!
//! [`decode`] checks all of it (length, magic, kind, CRC, counts, finite numbers, tile indices within the
//! grid's coordinate limit) and names what was wrong: a garbled message is refused whole, never half-merged.

use crate::tiles::{MapUpdate, TILE_CELLS, TileData};

/// The magic bytes that open every message.
pub const MAGIC: &[u8; 4] = b"RMF1";
/// Longest robot id.
pub const MAX_ROBOT_ID_LEN: usize = 64;
/// Most tiles in one message (a 100 x 100-tile map: 320 m square at 5 cm).
pub const MAX_TILES: usize = 10_000;

const KIND_MAP: u8 = 1;
const KIND_POSE: u8 = 2;
const KIND_DIAGNOSTICS: u8 = 3;

/// A robot's pose in its own map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseReport {
    /// x, m
    pub x_m: f64,
    /// y, m
    pub y_m: f64,
    /// heading, rad
    pub yaw_rad: f64,
}

/// What a message carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// map tiles
    Map(MapUpdate),
    /// the robot's pose
    Pose(PoseReport),
    /// the daemon's diagnostics, JSON
    Diagnostics(String),
}

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// the sender
    pub robot: String,
    /// the sender's sequence number for this kind (for maps: the update's)
    pub seq: u64,
    /// the sender's clock, ns
    pub stamp_ns: u64,
    /// the content
    pub payload: Payload,
}

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// shorter than its fields say
    #[error("truncated: {need} bytes needed, {have} present")]
    Truncated {
        /// bytes needed
        need: usize,
        /// bytes present
        have: usize,
    },
    /// not a fleet message
    #[error("bad magic")]
    BadMagic,
    /// checksum mismatch
    #[error("checksum mismatch: computed {computed:08x}, message says {stated:08x}")]
    BadChecksum {
        /// over the bytes received
        computed: u32,
        /// in the message
        stated: u32,
    },
    /// unknown kind byte
    #[error("unknown message kind {0}")]
    UnknownKind(u8),
    /// a field out of range
    #[error("invalid {field}: {reason}")]
    Invalid {
        /// the field
        field: &'static str,
        /// why
        reason: String,
    },
    /// bytes left over after the payload
    #[error("{0} trailing bytes")]
    Trailing(usize),
}

/// CRC-32 (IEEE 802.3, reflected, as zlib's `crc32`).
pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Encodes a message (ids longer than [`MAX_ROBOT_ID_LEN`] bytes are cut).
pub fn encode(m: &Message) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(MAGIC);
    let kind = match m.payload {
        Payload::Map(_) => KIND_MAP,
        Payload::Pose(_) => KIND_POSE,
        Payload::Diagnostics(_) => KIND_DIAGNOSTICS,
    };
    out.push(kind);
    let id = truncate_id(&m.robot);
    out.push(id.len() as u8);
    out.extend_from_slice(id.as_bytes());
    out.extend_from_slice(&m.seq.to_le_bytes());
    out.extend_from_slice(&m.stamp_ns.to_le_bytes());
    match &m.payload {
        Payload::Map(u) => {
            out.push(u8::from(u.full));
            out.extend_from_slice(&u.resolution_m.to_le_bytes());
            out.extend_from_slice(&(u.tiles.len() as u32).to_le_bytes());
            for t in &u.tiles {
                out.extend_from_slice(&t.tx.to_le_bytes());
                out.extend_from_slice(&t.ty.to_le_bytes());
                let mut mask = [0u8; TILE_CELLS / 8];
                for (i, v) in t.values.iter().enumerate().take(TILE_CELLS) {
                    if v.is_some() {
                        mask[i / 8] |= 1 << (i % 8);
                    }
                }
                out.extend_from_slice(&mask);
                for v in t.values.iter().take(TILE_CELLS).flatten() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        Payload::Pose(p) => {
            for v in [p.x_m, p.y_m, p.yaw_rad] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        Payload::Diagnostics(s) => {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        }
    }
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

fn truncate_id(id: &str) -> &str {
    let mut end = id.len().min(MAX_ROBOT_ID_LEN);
    while !id.is_char_boundary(end) {
        end -= 1;
    }
    &id[..end]
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let need = self.at.checked_add(n).ok_or(DecodeError::Truncated {
            need: usize::MAX,
            have: self.b.len(),
        })?;
        if need > self.b.len() {
            return Err(DecodeError::Truncated {
                need,
                have: self.b.len(),
            });
        }
        let s = &self.b[self.at..need];
        self.at = need;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.arr::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.arr()?))
    }
    fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.arr()?))
    }
    fn u64(&mut self) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.arr()?))
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.arr()?))
    }
}

fn invalid(field: &'static str, reason: impl Into<String>) -> DecodeError {
    DecodeError::Invalid {
        field,
        reason: reason.into(),
    }
}

/// Decodes and validates a message.
pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
    if bytes.len() < MAGIC.len() + 4 {
        return Err(DecodeError::Truncated {
            need: MAGIC.len() + 4,
            have: bytes.len(),
        });
    }
    if &bytes[..4] != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    let (body, tail) = bytes.split_at(bytes.len() - 4);
    let stated = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let computed = crc32(body);
    if computed != stated {
        return Err(DecodeError::BadChecksum { computed, stated });
    }
    let mut r = Reader { b: body, at: 4 };
    let kind = r.u8()?;
    let id_len = r.u8()? as usize;
    if id_len == 0 || id_len > MAX_ROBOT_ID_LEN {
        return Err(invalid("robot id", format!("length {id_len}")));
    }
    let robot = std::str::from_utf8(r.take(id_len)?)
        .map_err(|e| invalid("robot id", e.to_string()))?
        .to_string();
    if !valid_robot_id(&robot) {
        return Err(invalid("robot id", format!("{robot:?} is not [A-Za-z0-9_-]+")));
    }
    let seq = r.u64()?;
    let stamp_ns = r.u64()?;
    let payload = match kind {
        KIND_MAP => {
            let flags = r.u8()?;
            if flags > 1 {
                return Err(invalid("map flags", format!("{flags:#x}")));
            }
            let res = r.f64()?;
            if !(res.is_finite() && (0.005..=1.0).contains(&res)) {
                return Err(invalid("resolution_m", format!("{res}")));
            }
            let n = r.u32()? as usize;
            if n > MAX_TILES {
                return Err(invalid("tile count", format!("{n} > {MAX_TILES}")));
            }
            // The grid's coordinate limit, in tiles.
            let lim = (f64::from(ogm::MAX_ABS_COORD_M) / res / 64.0) as i64 + 1;
            let mut tiles = Vec::with_capacity(n.min(1024));
            for _ in 0..n {
                let tx = r.i32()?;
                let ty = r.i32()?;
                if i64::from(tx).abs() > lim || i64::from(ty).abs() > lim {
                    return Err(invalid("tile index", format!("({tx}, {ty}) beyond ±{lim}")));
                }
                let mask: [u8; TILE_CELLS / 8] = r.arr()?;
                let mut values = Vec::with_capacity(TILE_CELLS);
                for i in 0..TILE_CELLS {
                    if mask[i / 8] & (1 << (i % 8)) != 0 {
                        values.push(Some(i16::from_le_bytes(r.arr()?)));
                    } else {
                        values.push(None);
                    }
                }
                tiles.push(TileData { tx, ty, values });
            }
            Payload::Map(MapUpdate {
                seq,
                full: flags == 1,
                resolution_m: res,
                tiles,
            })
        }
        KIND_POSE => {
            let p = PoseReport {
                x_m: r.f64()?,
                y_m: r.f64()?,
                yaw_rad: r.f64()?,
            };
            if ![p.x_m, p.y_m, p.yaw_rad].iter().all(|v| v.is_finite()) {
                return Err(invalid("pose", "not finite"));
            }
            Payload::Pose(p)
        }
        KIND_DIAGNOSTICS => {
            let n = r.u32()? as usize;
            let s = std::str::from_utf8(r.take(n)?).map_err(|e| invalid("diagnostics", e.to_string()))?;
            Payload::Diagnostics(s.to_string())
        }
        k => return Err(DecodeError::UnknownKind(k)),
    };
    if r.at != body.len() {
        return Err(DecodeError::Trailing(body.len() - r.at));
    }
    Ok(Message {
        robot,
        seq,
        stamp_ns,
        payload,
    })
}

/// A robot id may be used in a key expression: 1 to 64 of `[A-Za-z0-9_-]`.
pub fn valid_robot_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= MAX_ROBOT_ID_LEN
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_map() -> Message {
        let mut values = vec![None; TILE_CELLS];
        values[0] = Some(1234);
        values[4095] = Some(-2000);
        Message {
            robot: "r1".into(),
            seq: 7,
            stamp_ns: 99,
            payload: Payload::Map(MapUpdate {
                seq: 7,
                full: false,
                resolution_m: 0.05,
                tiles: vec![TileData {
                    tx: -3,
                    ty: 2,
                    values,
                }],
            }),
        }
    }

    #[test]
    fn round_trip_of_every_kind() {
        let msgs = [
            sample_map(),
            Message {
                robot: "base-2".into(),
                seq: 1,
                stamp_ns: 2,
                payload: Payload::Pose(PoseReport {
                    x_m: 1.0,
                    y_m: -2.0,
                    yaw_rad: 0.5,
                }),
            },
            Message {
                robot: "r_3".into(),
                seq: 3,
                stamp_ns: 4,
                payload: Payload::Diagnostics("{\"a\":1}".into()),
            },
        ];
        for m in msgs {
            assert_eq!(decode(&encode(&m)).unwrap(), m);
        }
        // 2 observed cells: header + 8 + 512 + 4.
        assert_eq!(
            encode(&sample_map()).len(),
            4 + 1 + 1 + 2 + 16 + 1 + 8 + 4 + 8 + 512 + 4 + 4
        );
    }

    #[test]
    fn every_flipped_byte_and_every_truncation_is_refused() {
        let b = encode(&sample_map());
        for i in 0..b.len() {
            let mut c = b.clone();
            c[i] ^= 0x5a;
            assert!(decode(&c).is_err(), "byte {i}");
        }
        for n in 0..b.len() {
            assert!(decode(&b[..n]).is_err(), "length {n}");
        }
        assert_eq!(decode(b"hello world!"), Err(DecodeError::BadMagic));
    }

    #[test]
    fn crc_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn bad_ids_are_refused() {
        assert!(valid_robot_id("robot-1_a"));
        for bad in ["", "a/b", "a*", "ä", &"x".repeat(65)] {
            assert!(!valid_robot_id(bad), "{bad}");
        }
    }
}
