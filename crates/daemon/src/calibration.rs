//! The radar's online angle calibration kept between runs (`radar.calibration_file`).
//!
//! [`ekf::AzimuthCalibrator`] learns the board's angle error from the Doppler of static points while the
//! robot drives straight. The error is the board's (its channel phases, the mount), not the run's, but the
//! first seconds of a run read the scene as much as the board: a scene seen mostly on one side biases them.
//! So the daemon keeps the estimate in a small TOML file: [`load`] at the start (the run goes on from it,
//! trusted no more than `azimuth_calibration.carried_min_sigma`), [`save`] every `radar.calibration_save_s`
//! and at the stop. A log records the estimate its run started from, so a replay starts from the same one
//! and draws the same map.
//!
//! A file that cannot be read or does not fit the configuration (another polynomial degree) is not an
//! error that stops the daemon: the caller says so in a WARN and starts from nothing, and the next save
//! replaces the file.
//!
//! ```
//! use radarmap::calibration;
//!
//! let dir = std::env::temp_dir().join(format!("radarmap-cal-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("radar_angle.toml");
//! let cfg = ekf::AzimuthCalibrationConfig::default();
//! assert_eq!(calibration::load(&path, &cfg).unwrap(), None); // no file yet: from nothing
//! let state = ekf::AzimuthCalibrator::new(cfg.clone()).unwrap().state();
//! calibration::save(&path, &state).unwrap();
//! assert_eq!(calibration::load(&path, &cfg).unwrap(), Some(state));
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

use ekf::{AzimuthCalibrationConfig, AzimuthCalibrationState, AzimuthCalibrator};

/// Why a calibration file could not be used or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    /// The file exists but could not be read.
    #[error("{}: cannot read the saved angle calibration: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not a saved angle calibration.
    #[error("{}: not a saved angle calibration: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    /// It is one, but not for this configuration (or its numbers are unusable).
    #[error("{}: {source}", path.display())]
    DoesNotFit {
        path: PathBuf,
        #[source]
        source: ekf::AzimuthCalibrationError,
    },
    /// It could not be written.
    #[error("{}: cannot write the angle calibration: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The first lines of every file [`save`] writes.
const HEADER: &str = "# radarmap's online angle calibration of the radar ([azimuth_calibration]), written by the daemon.\n\
# Delete this file after turning or replacing the radar: the next run then starts from nothing.\n\
# shift_at_boresight_deg and coefficients are for reading; the daemon starts from the information.\n";

/// The file's text: the state, and the shift at the boresight in degrees for a person reading it.
pub fn to_toml(state: &AzimuthCalibrationState) -> String {
    // (plain numbers and a list of them: serialising cannot fail; an empty body would read as a bad file)
    let body = toml::to_string(state).unwrap_or_default();
    format!(
        "{HEADER}# shift_at_boresight_deg = {:.3}\n{body}",
        state.correction_at_boresight_deg()
    )
}

/// Parses a file's text (or a log's recorded start) and checks it fits `cfg`.
pub fn from_toml(text: &str, cfg: &AzimuthCalibrationConfig) -> Result<AzimuthCalibrationState, String> {
    let state: AzimuthCalibrationState = toml::from_str(text).map_err(|e| e.to_string())?;
    check_fits(&state, cfg).map_err(|e| e.to_string())?;
    Ok(state)
}

fn check_fits(
    state: &AzimuthCalibrationState,
    cfg: &AzimuthCalibrationConfig,
) -> Result<(), ekf::AzimuthCalibrationError> {
    let mut scratch = AzimuthCalibrator::new(cfg.clone())?;
    scratch.start_from(state)
}

/// Reads the saved calibration at `path`: `None` when there is no file yet.
pub fn load(
    path: &Path,
    cfg: &AzimuthCalibrationConfig,
) -> Result<Option<AzimuthCalibrationState>, CalibrationFileError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(CalibrationFileError::Read {
                path: path.into(),
                source,
            });
        }
    };
    let state: AzimuthCalibrationState = toml::from_str(&text).map_err(|e| CalibrationFileError::Parse {
        path: path.into(),
        message: e.to_string(),
    })?;
    check_fits(&state, cfg).map_err(|source| CalibrationFileError::DoesNotFit {
        path: path.into(),
        source,
    })?;
    Ok(Some(state))
}

/// Writes `state` to `path` whole or not at all: a temporary file beside it, synced, then renamed over it
/// (a power cut leaves the old file or the new one). The directory must exist (systemd's
/// `StateDirectory=radarmap` makes `/var/lib/radarmap`).
pub fn save(path: &Path, state: &AzimuthCalibrationState) -> Result<(), CalibrationFileError> {
    let err = |source| CalibrationFileError::Write {
        path: path.into(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(to_toml(state).as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("radarmap-cal-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn some_state() -> AzimuthCalibrationState {
        AzimuthCalibrationState {
            degree: 0,
            coefficients: vec![-0.0151],
            information: vec![2.5e5],
            vector: vec![-3775.0],
            frames_used: 1200,
            points_used: 60_000,
        }
    }

    #[test]
    fn a_saved_file_reads_back_the_same_and_says_the_shift_in_degrees() {
        let d = dir("roundtrip");
        let path = d.join("radar_angle.toml");
        save(&path, &some_state()).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("shift_at_boresight_deg = -0.865"), "{text}");
        assert!(!d.join("radar_angle.toml.tmp").exists());
        let cfg = AzimuthCalibrationConfig::default();
        assert_eq!(load(&path, &cfg).unwrap(), Some(some_state()));
        assert_eq!(from_toml(&text, &cfg).unwrap(), some_state());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_bad_or_unfitting_file_is_an_error_that_names_it_and_a_missing_one_is_none() {
        let d = dir("bad");
        let cfg = AzimuthCalibrationConfig::default();
        assert!(load(&d.join("none.toml"), &cfg).unwrap().is_none());
        let garbage = d.join("garbage.toml");
        std::fs::write(&garbage, "degree = \"zero\"\n").unwrap();
        let e = load(&garbage, &cfg).unwrap_err();
        assert!(matches!(e, CalibrationFileError::Parse { .. }), "{e}");
        assert!(e.to_string().contains("garbage.toml"), "{e}");
        let other = d.join("degree2.toml");
        save(
            &other,
            &AzimuthCalibrationState {
                degree: 2,
                coefficients: vec![0.0; 3],
                information: vec![0.0; 9],
                vector: vec![0.0; 3],
                frames_used: 0,
                points_used: 0,
            },
        )
        .unwrap();
        let e = load(&other, &cfg).unwrap_err();
        assert!(matches!(e, CalibrationFileError::DoesNotFit { .. }), "{e}");
        assert!(e.to_string().contains("degree 2"), "{e}");
        // A directory that does not exist: the write fails and says where.
        let e = save(&d.join("no/such/dir.toml"), &some_state()).unwrap_err();
        assert!(matches!(e, CalibrationFileError::Write { .. }), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
