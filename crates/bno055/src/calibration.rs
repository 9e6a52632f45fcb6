//! Calibration offsets (registers 0x55..=0x6A, 22 bytes) and their file.
//!
//! The chip forgets its calibration at power-off (spec §1.7). Once CALIB_STAT reads 0xFF the driver reads the 22
//! bytes in one burst in CONFIG mode (reading in chunks can give inconsistent data, kernel `bno055.c`), and
//! [`save`] writes them atomically: a temporary file in the same directory, `fsync`, `rename`, then an fsync of
//! the directory, so a power cut leaves either the old file or the new one, never a torn one.
//!
//! File format ([`FILE_LEN`] = 32 bytes): magic `b"B055CAL"` (7), format version 1 (1), the 22 register bytes
//! in register order (22), CRC-16/CCITT-FALSE over everything before it, little-endian (2).
//! A file of another size, with another magic or version, with a bad CRC or with a zero or out-of-range radius
//! is refused with a [`CalibFileError`] naming what was wrong, and is never written to the chip.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::registers::le_i16;

/// Bytes of calibration data on the chip (0x55..=0x6A).
pub const CALIB_LEN: usize = 22;
/// File magic.
pub const FILE_MAGIC: &[u8; 7] = b"B055CAL";
/// File format version.
pub const FILE_VERSION: u8 = 1;
/// Size of a calibration file.
pub const FILE_LEN: usize = FILE_MAGIC.len() + 1 + CALIB_LEN + 2;
/// Accelerometer radius bound, LSB (Adafruit `adafruit_bno055_offsets_t` comment: ±1000).
pub const ACC_RADIUS_MAX: i16 = 1000;
/// Magnetometer radius bound, LSB (same source: ±960).
pub const MAG_RADIUS_MAX: i16 = 960;

/// The 22 calibration bytes, in register order: accel offset x,y,z, mag offset x,y,z, gyro offset x,y,z,
/// accel radius, mag radius (int16 little-endian each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CalibrationOffsets(pub [u8; CALIB_LEN]);

impl CalibrationOffsets {
    /// Accelerometer offsets, LSB.
    pub fn accel_offset(&self) -> [i16; 3] {
        [0, 2, 4].map(|o| le_i16(&self.0, o))
    }
    /// Magnetometer offsets, LSB.
    pub fn mag_offset(&self) -> [i16; 3] {
        [6, 8, 10].map(|o| le_i16(&self.0, o))
    }
    /// Gyroscope offsets, LSB.
    pub fn gyro_offset(&self) -> [i16; 3] {
        [12, 14, 16].map(|o| le_i16(&self.0, o))
    }
    /// Accelerometer radius, LSB.
    pub fn accel_radius(&self) -> i16 {
        le_i16(&self.0, 18)
    }
    /// Magnetometer radius, LSB.
    pub fn mag_radius(&self) -> i16 {
        le_i16(&self.0, 20)
    }

    /// Checks what can be checked: radii positive and in range. A zero MAG_RADIUS written to the chip gives
    /// SYS_ERR "fusion algorithm configuration error" (Bosch community thread, spec §1.7).
    pub fn validate(&self) -> Result<(), CalibFileError> {
        let acc = self.accel_radius();
        if !(1..=ACC_RADIUS_MAX).contains(&acc) {
            return Err(CalibFileError::BadRadius {
                field: "accel_radius",
                value: acc,
            });
        }
        let mag = self.mag_radius();
        if !(1..=MAG_RADIUS_MAX).contains(&mag) {
            return Err(CalibFileError::BadRadius {
                field: "mag_radius",
                value: mag,
            });
        }
        Ok(())
    }

    /// The file bytes.
    pub fn to_file_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(FILE_LEN);
        v.extend_from_slice(FILE_MAGIC);
        v.push(FILE_VERSION);
        v.extend_from_slice(&self.0);
        let crc = crc16_ccitt(&v);
        v.extend_from_slice(&crc.to_le_bytes());
        v
    }

    /// Parses file bytes, checking size, magic, version, CRC and radii.
    pub fn from_file_bytes(bytes: &[u8]) -> Result<CalibrationOffsets, CalibFileError> {
        if bytes.len() != FILE_LEN {
            return Err(CalibFileError::WrongSize {
                expected: FILE_LEN,
                found: bytes.len(),
            });
        }
        let (body, crc_bytes) = bytes.split_at(FILE_LEN - 2);
        if body.get(..FILE_MAGIC.len()) != Some(&FILE_MAGIC[..]) {
            return Err(CalibFileError::BadMagic);
        }
        let version = body.get(FILE_MAGIC.len()).copied().unwrap_or(0);
        if version != FILE_VERSION {
            return Err(CalibFileError::UnsupportedVersion(version));
        }
        let stored = u16::from_le_bytes([
            crc_bytes.first().copied().unwrap_or(0),
            crc_bytes.get(1).copied().unwrap_or(0),
        ]);
        let computed = crc16_ccitt(body);
        if stored != computed {
            return Err(CalibFileError::BadChecksum { stored, computed });
        }
        let mut data = [0u8; CALIB_LEN];
        let start = FILE_MAGIC.len() + 1;
        data.copy_from_slice(body.get(start..start + CALIB_LEN).unwrap_or(&[0; CALIB_LEN]));
        let offsets = CalibrationOffsets(data);
        offsets.validate()?;
        Ok(offsets)
    }
}

/// What is wrong with a calibration file.
#[derive(Debug, Error)]
pub enum CalibFileError {
    /// Could not read or write it.
    #[error("calibration file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Truncated or padded.
    #[error("calibration file is {found} bytes, expected {expected} (truncated or not a calibration file)")]
    WrongSize {
        /// Size of a valid file.
        expected: usize,
        /// Size found.
        found: usize,
    },
    /// Does not start with `B055CAL`.
    #[error("calibration file does not start with the B055CAL magic")]
    BadMagic,
    /// Another format version.
    #[error("calibration file format version {0} is not supported (expected 1)")]
    UnsupportedVersion(u8),
    /// Corrupt.
    #[error("calibration file checksum mismatch: stored 0x{stored:04X}, computed 0x{computed:04X} (corrupt)")]
    BadChecksum {
        /// CRC in the file.
        stored: u16,
        /// CRC of the content.
        computed: u16,
    },
    /// A radius is zero, negative or out of range.
    #[error("calibration {field} = {value} LSB is out of range")]
    BadRadius {
        /// `accel_radius` or `mag_radius`.
        field: &'static str,
        /// The value.
        value: i16,
    },
}

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF).
pub fn crc16_ccitt(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Loads and checks a calibration file. `Ok(None)` if it does not exist.
pub fn load(path: &Path) -> Result<Option<CalibrationOffsets>, CalibFileError> {
    match fs::read(path) {
        Ok(bytes) => CalibrationOffsets::from_file_bytes(&bytes).map(Some),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(CalibFileError::Io {
            path: path.to_owned(),
            source,
        }),
    }
}

/// Saves atomically: temporary file beside `path`, write, fsync, rename over `path`, fsync the directory.
pub fn save(path: &Path, offsets: &CalibrationOffsets) -> Result<(), CalibFileError> {
    let io_err = |source| CalibFileError::Io {
        path: path.to_owned(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bno055-calibration".to_owned());
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(&offsets.to_file_bytes())?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        // Make the rename itself durable.
        fs::File::open(&dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(io_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn example() -> CalibrationOffsets {
        let mut d = [0u8; CALIB_LEN];
        for (i, b) in d.iter_mut().enumerate() {
            *b = (i as u8).wrapping_mul(7);
        }
        d[18..20].copy_from_slice(&1000i16.to_le_bytes());
        d[20..22].copy_from_slice(&700i16.to_le_bytes());
        CalibrationOffsets(d)
    }

    #[test]
    fn file_round_trips() {
        let o = example();
        let b = o.to_file_bytes();
        assert_eq!(b.len(), FILE_LEN);
        assert_eq!(CalibrationOffsets::from_file_bytes(&b).unwrap(), o);
        assert_eq!(o.accel_radius(), 1000);
        assert_eq!(o.mag_radius(), 700);
    }

    #[test]
    fn every_single_bit_flip_is_detected() {
        let b = example().to_file_bytes();
        for i in 0..b.len() * 8 {
            let mut c = b.clone();
            c[i / 8] ^= 1 << (i % 8);
            assert!(CalibrationOffsets::from_file_bytes(&c).is_err(), "bit {i}");
        }
    }

    #[test]
    fn truncated_file_names_its_size() {
        let b = example().to_file_bytes();
        match CalibrationOffsets::from_file_bytes(&b[..20]) {
            Err(CalibFileError::WrongSize { expected, found }) => {
                assert_eq!((expected, found), (FILE_LEN, 20))
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn zero_mag_radius_is_refused() {
        let mut o = example();
        o.0[20] = 0;
        o.0[21] = 0;
        let b = o.to_file_bytes();
        assert!(matches!(
            CalibrationOffsets::from_file_bytes(&b),
            Err(CalibFileError::BadRadius {
                field: "mag_radius",
                value: 0
            })
        ));
    }

    #[test]
    fn save_is_atomic_and_load_reads_it_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("imu.cal");
        assert!(load(&p).unwrap().is_none());
        save(&p, &example()).unwrap();
        assert_eq!(load(&p).unwrap(), Some(example()));
        // No temporary file is left behind.
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // Overwrite keeps one valid file.
        let mut o2 = example();
        o2.0[0] = 99;
        save(&p, &o2).unwrap();
        assert_eq!(load(&p).unwrap(), Some(o2));
    }

    #[test]
    fn save_into_missing_directory_reports_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("nope/imu.cal");
        let e = save(&p, &example()).unwrap_err();
        assert!(e.to_string().contains("imu.cal"), "{e}");
    }
}
