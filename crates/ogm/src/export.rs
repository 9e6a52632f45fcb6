//! Map export: the ROS occupancy array, map_saver PGM + YAML (ROS1 exact, nav2 optional), PNG, and a
//! loader with map_server's semantics.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::config::probability;
use crate::grid::{CellBounds, OccupancyGrid, TILE_BITS, TILE_MASK};

/// A 2D occupancy array in the ROS `nav_msgs/OccupancyGrid` convention: row-major, row 0 = min y,
/// `-1` unknown, `0..=100` occupancy. The origin is the lower-left corner of cell (0, 0), yaw 0.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyArray {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell edge length, metres.
    pub resolution_m: f64,
    /// x of the lower-left corner of cell (0, 0), map frame.
    pub origin_x_m: f64,
    /// y of the lower-left corner of cell (0, 0), map frame.
    pub origin_y_m: f64,
    /// `width * height` values, row 0 = min y.
    pub data: Vec<i8>,
}

/// How grid cells become array values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CellValues {
    /// 100 if occupied (log-odds >= the grid's threshold), 0 if free, -1 unknown: octomap_server's
    /// `projected_map`. map_saver then writes exactly OctoMap's 0 / 254 / 205 picture.
    #[default]
    Trinary,
    /// `round(100 * probability)`, -1 unknown (map_saver then thresholds it at 65 / 25).
    Probability,
}

impl OccupancyArray {
    /// Value at column `x`, row `y` (row 0 = min y); `None` outside.
    pub fn get(&self, x: u32, y: u32) -> Option<i8> {
        if x >= self.width || y >= self.height {
            return None;
        }
        self.data
            .get(y as usize * self.width as usize + x as usize)
            .copied()
    }
}

impl OccupancyGrid {
    /// The known part of the map (cropped to [`OccupancyGrid::known_bounds`]) as an occupancy array.
    /// An empty map gives a 0 x 0 array at origin (0, 0).
    pub fn to_occupancy_array(&self, values: CellValues) -> OccupancyArray {
        match self.known_bounds() {
            Some(b) => self.to_occupancy_array_in(b, values),
            None => OccupancyArray {
                width: 0,
                height: 0,
                resolution_m: self.resolution_m(),
                origin_x_m: 0.0,
                origin_y_m: 0.0,
                data: Vec::new(),
            },
        }
    }

    /// The cells within `bounds` (inclusive cell indices) as an occupancy array.
    pub fn to_occupancy_array_in(&self, bounds: CellBounds, values: CellValues) -> OccupancyArray {
        let res = self.resolution_m();
        let (w, h) = (bounds.width(), bounds.height());
        let mut data = vec![-1i8; w as usize * h as usize];
        let occ = self.params().occupied;
        for t in &self.tiles {
            let (bx, by) = (t.tx << TILE_BITS, t.ty << TILE_BITS);
            if bx + TILE_MASK < bounds.min_kx
                || bx > bounds.max_kx
                || by + TILE_MASK < bounds.min_ky
                || by > bounds.max_ky
            {
                continue;
            }
            for (i, c) in t.cells.iter().enumerate() {
                if c.stamp == 0 {
                    continue;
                }
                let kx = bx + (i as i32 & TILE_MASK);
                let ky = by + (i as i32 >> TILE_BITS);
                if kx < bounds.min_kx || kx > bounds.max_kx || ky < bounds.min_ky || ky > bounds.max_ky {
                    continue;
                }
                let v = match values {
                    CellValues::Trinary => {
                        if c.lo >= occ {
                            100
                        } else {
                            0
                        }
                    }
                    CellValues::Probability => (probability(c.lo) * 100.0).round().clamp(0.0, 100.0) as i8,
                };
                let idx = (ky - bounds.min_ky) as usize * w as usize + (kx - bounds.min_kx) as usize;
                if let Some(d) = data.get_mut(idx) {
                    *d = v;
                }
            }
        }
        OccupancyArray {
            width: w,
            height: h,
            resolution_m: res,
            origin_x_m: f64::from(bounds.min_kx) * res,
            origin_y_m: f64::from(bounds.min_ky) * res,
            data,
        }
    }
}

/// Which map_saver to imitate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MapSaverFlavor {
    /// ROS1 `map_server/map_saver` (navigation @ noetic): `--occ 65 --free 25`, the
    /// `# CREATOR: map_saver.cpp` PGM header, and its printf YAML with hard-coded 0.65 / 0.196.
    Ros1,
    /// nav2 `map_saver` in trinary mode: `d <= rint(100 free)` -> 254, `d >= rint(100 occupied)` -> 0,
    /// yaml-cpp YAML at 3 significant digits with a `mode: trinary` key. Defaults 0.65 / 0.25.
    Nav2 {
        /// occupied_thresh (default 0.65).
        occupied_thresh: f64,
        /// free_thresh (default 0.25).
        free_thresh: f64,
    },
}

impl MapSaverFlavor {
    /// nav2 with its default thresholds.
    pub fn nav2_default() -> Self {
        MapSaverFlavor::Nav2 {
            occupied_thresh: 0.65,
            free_thresh: 0.25,
        }
    }
}

/// Errors writing a map.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Writing a file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("encoding PNG {path}: {msg}")]
    Png {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// The encoder's message.
        msg: String,
    },
    /// Invalid nav2 thresholds (nav2's checkSaveParameters rules).
    #[error("invalid map_saver thresholds occupied {occupied} free {free}: need 0 <= free < occupied <= 1")]
    Thresholds {
        /// occupied_thresh.
        occupied: f64,
        /// free_thresh.
        free: f64,
    },
}

/// The trinary pixel map_saver writes for one cell value `d` (0 occupied, 254 free, 205 unknown).
pub fn map_saver_pixel(d: i8, flavor: MapSaverFlavor) -> u8 {
    match flavor {
        MapSaverFlavor::Ros1 => {
            if (0..=25).contains(&d) {
                254
            } else if d >= 65 {
                0
            } else {
                205
            }
        }
        MapSaverFlavor::Nav2 {
            occupied_thresh,
            free_thresh,
        } => {
            let (occ, free) = (
                (occupied_thresh * 100.0).round_ties_even(),
                (free_thresh * 100.0).round_ties_even(),
            );
            let d = f64::from(d);
            if !(0.0..=100.0).contains(&d) {
                205
            } else if d <= free {
                254
            } else if d >= occ {
                0
            } else {
                205
            }
        }
    }
}

/// Map trinary pixel values (row 0 = max y) as map_saver computes them from the array.
pub fn map_saver_pixels(map: &OccupancyArray, flavor: MapSaverFlavor) -> Vec<u8> {
    let (w, h) = (map.width as usize, map.height as usize);
    let mut out = Vec::with_capacity(w * h);
    let pix = |d: i8| map_saver_pixel(d, flavor);
    for row in (0..h).rev() {
        let start = row * w;
        match map.data.get(start..start + w) {
            Some(r) => out.extend(r.iter().map(|&d| pix(d))),
            None => out.extend(std::iter::repeat_n(205u8, w)),
        }
    }
    out
}

/// The PGM (P5) file map_saver writes for this array.
pub fn map_saver_pgm(map: &OccupancyArray, flavor: MapSaverFlavor) -> Vec<u8> {
    let mut out = match flavor {
        MapSaverFlavor::Ros1 => format!(
            "P5\n# CREATOR: map_saver.cpp {:.3} m/pix\n{} {}\n255\n",
            map.resolution_m, map.width, map.height
        ),
        MapSaverFlavor::Nav2 { .. } => format!("P5\n{} {}\n255\n", map.width, map.height),
    }
    .into_bytes();
    out.extend(map_saver_pixels(map, flavor));
    out
}

/// `%.3g` as C++ streams print a double at precision 3 (yaml-cpp's `YAML::Precision(3)`).
pub(crate) fn fmt_g3(v: f64) -> String {
    if v == 0.0 {
        return if v.is_sign_negative() {
            "-0".into()
        } else {
            "0".into()
        };
    }
    if !v.is_finite() {
        return if v.is_nan() {
            ".nan".into()
        } else if v > 0.0 {
            ".inf".into()
        } else {
            "-.inf".into()
        };
    }
    let e = format!("{v:.2e}");
    let (mant, exp) = e.split_once('e').unwrap_or((&e, "0"));
    let x: i32 = exp.parse().unwrap_or(0);
    let strip = |s: String| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if (-4..3).contains(&x) {
        strip(format!("{:.*}", (2 - x) as usize, v))
    } else {
        let m = strip(mant.to_string());
        format!("{m}e{}{:02}", if x < 0 { '-' } else { '+' }, x.abs())
    }
}

/// The YAML file map_saver writes next to the image. `image_file` is written as given (use the file name
/// so the YAML and image can move together; map_server resolves it relative to the YAML).
pub fn map_saver_yaml(map: &OccupancyArray, image_file: &str, flavor: MapSaverFlavor) -> String {
    match flavor {
        MapSaverFlavor::Ros1 => format!(
            "image: {}\nresolution: {:.6}\norigin: [{:.6}, {:.6}, {:.6}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\n",
            image_file, map.resolution_m as f32, map.origin_x_m, map.origin_y_m, 0.0
        ),
        MapSaverFlavor::Nav2 {
            occupied_thresh,
            free_thresh,
        } => {
            let mut s = String::new();
            let _ = writeln!(s, "image: {image_file}");
            let _ = writeln!(s, "mode: trinary");
            let _ = writeln!(s, "resolution: {}", fmt_g3(f64::from(map.resolution_m as f32)));
            let _ = writeln!(
                s,
                "origin: [{}, {}, 0]",
                fmt_g3(map.origin_x_m),
                fmt_g3(map.origin_y_m)
            );
            let _ = writeln!(s, "negate: 0");
            let _ = writeln!(s, "occupied_thresh: {}", fmt_g3(occupied_thresh));
            let _ = write!(s, "free_thresh: {}", fmt_g3(free_thresh));
            s
        }
    }
}

/// Paths written by [`save_map`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapFiles {
    /// The PGM image.
    pub image: PathBuf,
    /// The YAML metadata.
    pub yaml: PathBuf,
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    std::fs::write(path, bytes).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The array as it is written to files: an empty one (no known cell, 0 x 0) becomes one unknown cell at its
/// origin, because image formats and their readers (PNG encoders, map_server's PGM loader) refuse a zero
/// width. An empty map is still a map: all unknown.
fn writable(map: &OccupancyArray) -> std::borrow::Cow<'_, OccupancyArray> {
    if map.width > 0 && map.height > 0 && map.data.len() >= map.width as usize * map.height as usize {
        std::borrow::Cow::Borrowed(map)
    } else {
        std::borrow::Cow::Owned(OccupancyArray {
            width: 1,
            height: 1,
            data: vec![-1],
            ..map.clone()
        })
    }
}

/// Writes `<stem>.pgm` and `<stem>.yaml` exactly as map_saver would for this array
/// (`map_saver -f <stem>`), with the image named by its file name in the YAML. An empty array is written
/// as one unknown cell at its origin (a valid 1 x 1 map, all unknown).
pub fn save_map(map: &OccupancyArray, stem: &Path, flavor: MapSaverFlavor) -> Result<MapFiles, ExportError> {
    let map = &*writable(map);
    if let MapSaverFlavor::Nav2 {
        occupied_thresh,
        free_thresh,
    } = flavor
        && !(free_thresh >= 0.0 && occupied_thresh <= 1.0 && occupied_thresh > free_thresh)
    {
        return Err(ExportError::Thresholds {
            occupied: occupied_thresh,
            free: free_thresh,
        });
    }
    let image = stem.with_extension("pgm");
    let yaml = stem.with_extension("yaml");
    let image_name = image
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    write_file(&image, &map_saver_pgm(map, flavor))?;
    write_file(&yaml, map_saver_yaml(map, &image_name, flavor).as_bytes())?;
    Ok(MapFiles { image, yaml })
}

/// An 8-bit grayscale PNG of the map for people: the ROS1 map_saver pixels (0 occupied, 254 free,
/// 205 unknown), first row = max y, each cell drawn as `scale x scale` pixels (scale 0 is treated as 1).
/// An empty array gives one unknown cell.
pub fn map_png(map: &OccupancyArray, scale: u32) -> Result<Vec<u8>, ExportError> {
    let map = &*writable(map);
    let scale = scale.max(1) as usize;
    let pix = map_saver_pixels(map, MapSaverFlavor::Ros1);
    let (w, h) = (map.width as usize, map.height as usize);
    let err = |e: png::EncodingError| ExportError::Png {
        path: PathBuf::from("<memory>"),
        msg: e.to_string(),
    };
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, (w * scale) as u32, (h * scale) as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::High);
        let mut wr = enc.write_header().map_err(err)?;
        let mut img = Vec::with_capacity(w * h * scale * scale);
        for row in pix.chunks(w.max(1)).take(h) {
            let line: Vec<u8> = row.iter().flat_map(|&p| std::iter::repeat_n(p, scale)).collect();
            for _ in 0..scale {
                img.extend_from_slice(&line);
            }
        }
        wr.write_image_data(&img).map_err(err)?;
        wr.finish().map_err(err)?;
    }
    Ok(out)
}

/// Writes [`map_png`] to `path`.
pub fn save_png(map: &OccupancyArray, path: &Path, scale: u32) -> Result<(), ExportError> {
    let bytes = map_png(map, scale).map_err(|e| match e {
        ExportError::Png { msg, .. } => ExportError::Png {
            path: path.to_path_buf(),
            msg,
        },
        other => other,
    })?;
    write_file(path, &bytes)
}

// ------------------------------------------------------------------------------------------- loading

/// Errors loading a map_server map.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Reading a file failed.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A YAML line could not be parsed.
    #[error("{path}:{line}: {msg}")]
    Yaml {
        /// The YAML file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// A required key is missing (map_server requires image, resolution, origin, negate, occupied_thresh,
    /// free_thresh).
    #[error("{path}: missing key `{key}`")]
    MissingKey {
        /// The YAML file.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
    /// The image is not a readable P5 PGM or PNG.
    #[error("image {path}: {msg}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What was wrong.
        msg: String,
    },
}

/// map_server's interpretation modes (the YAML `mode` key).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadMode {
    /// 100 / 0 / -1 by the thresholds (the default).
    Trinary,
    /// Thresholds, and `1 + 98 * ratio` between them.
    Scale,
    /// The pixel value verbatim.
    Raw,
}

/// The metadata of a map_server YAML file.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMetadata {
    /// The image path as written.
    pub image: String,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// `[x, y, yaw]` of the lower-left pixel.
    pub origin: [f64; 3],
    /// Invert the image.
    pub negate: bool,
    /// occupied_thresh.
    pub occupied_thresh: f64,
    /// free_thresh.
    pub free_thresh: f64,
    /// mode (trinary if absent).
    pub mode: LoadMode,
}

/// Parses a map_server YAML document (the flat subset map_server uses).
pub fn parse_map_yaml(text: &str, path: &Path) -> Result<MapMetadata, LoadError> {
    let err = |line: usize, msg: String| LoadError::Yaml {
        path: path.to_path_buf(),
        line,
        msg,
    };
    let (mut image, mut resolution, mut origin, mut negate, mut occ, mut free, mut mode) =
        (None, None, None, None, None, None, LoadMode::Trinary);
    for (i, raw) in text.lines().enumerate() {
        let n = i + 1;
        let line = raw.split(" #").next().unwrap_or("").trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((k, v)) = line.split_once(':') else {
            return Err(err(n, format!("expected `key: value`, got `{line}`")));
        };
        let (k, v) = (k.trim(), v.trim().trim_matches('"').trim_matches('\''));
        let num = |v: &str| -> Result<f64, LoadError> {
            v.parse::<f64>()
                .map_err(|_| err(n, format!("`{k}`: `{v}` is not a number")))
        };
        match k {
            "image" => image = Some(v.to_string()),
            "resolution" => resolution = Some(num(v)?),
            "origin" => {
                let inner = v
                    .strip_prefix('[')
                    .and_then(|s| s.strip_suffix(']'))
                    .ok_or_else(|| err(n, format!("`origin`: expected [x, y, yaw], got `{v}`")))?;
                let vals: Vec<f64> = inner
                    .split(',')
                    .map(|s| num(s.trim()))
                    .collect::<Result<_, _>>()?;
                let [x, y, yaw] = vals[..] else {
                    return Err(err(
                        n,
                        format!("`origin`: expected 3 numbers, got {}", vals.len()),
                    ));
                };
                origin = Some([x, y, yaw]);
            }
            "negate" => {
                negate = Some(match v {
                    "0" | "false" => false,
                    "1" | "true" => true,
                    _ => return Err(err(n, format!("`negate`: expected 0 or 1, got `{v}`"))),
                })
            }
            "occupied_thresh" => occ = Some(num(v)?),
            "free_thresh" => free = Some(num(v)?),
            "mode" => {
                mode = match v {
                    "trinary" => LoadMode::Trinary,
                    "scale" => LoadMode::Scale,
                    "raw" => LoadMode::Raw,
                    _ => return Err(err(n, format!("`mode`: unknown mode `{v}`"))),
                }
            }
            _ => {}
        }
    }
    let missing = |key| LoadError::MissingKey {
        path: path.to_path_buf(),
        key,
    };
    Ok(MapMetadata {
        image: image.ok_or_else(|| missing("image"))?,
        resolution_m: resolution.ok_or_else(|| missing("resolution"))?,
        origin: origin.ok_or_else(|| missing("origin"))?,
        negate: negate.ok_or_else(|| missing("negate"))?,
        occupied_thresh: occ.ok_or_else(|| missing("occupied_thresh"))?,
        free_thresh: free.ok_or_else(|| missing("free_thresh"))?,
        mode,
    })
}

/// A decoded image: width, height, channels per pixel, whether the last channel is alpha, row-major
/// bytes with row 0 = top.
struct Image {
    w: usize,
    h: usize,
    channels: usize,
    alpha: bool,
    pix: Vec<u8>,
}

/// Parses a binary P5 PGM with maxval <= 255. Returns `(width, height, pixels)`, row 0 = top.
pub fn parse_pgm(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let mut fields = Vec::new();
    let mut i = 0usize;
    while fields.len() < 4 {
        while bytes.get(i).is_some_and(|b| b.is_ascii_whitespace()) {
            i += 1;
        }
        match bytes.get(i) {
            None => return Err("truncated header".into()),
            Some(b'#') => {
                while bytes.get(i).is_some_and(|&b| b != b'\n') {
                    i += 1;
                }
                continue;
            }
            Some(_) => {}
        }
        let j = i;
        while bytes.get(i).is_some_and(|b| !b.is_ascii_whitespace()) {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[j..i]).into_owned());
    }
    i += 1; // one whitespace byte after maxval
    if fields[0] != "P5" {
        return Err(format!("not a P5 PGM (magic `{}`)", fields[0]));
    }
    let parse = |s: &str, what: &str| s.parse::<u32>().map_err(|_| format!("bad {what} `{s}`"));
    let (w, h, maxval) = (
        parse(&fields[1], "width")?,
        parse(&fields[2], "height")?,
        parse(&fields[3], "maxval")?,
    );
    if maxval == 0 || maxval > 255 {
        return Err(format!("maxval {maxval} unsupported (need 1..=255)"));
    }
    let n = w as usize * h as usize;
    let pix = bytes.get(i..i + n).ok_or_else(|| {
        format!(
            "truncated pixels: need {n} bytes, have {}",
            bytes.len().saturating_sub(i)
        )
    })?;
    Ok((w, h, pix.to_vec()))
}

fn decode_image(bytes: &[u8]) -> Result<Image, String> {
    if bytes.starts_with(b"P5") {
        let (w, h, pix) = parse_pgm(bytes)?;
        return Ok(Image {
            w: w as usize,
            h: h as usize,
            channels: 1,
            alpha: false,
            pix,
        });
    }
    if bytes.starts_with(b"\x89PNG") {
        let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
        dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = dec.read_info().map_err(|e| e.to_string())?;
        let size = reader.output_buffer_size().ok_or("PNG too large")?;
        let mut buf = vec![0u8; size];
        let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
        let (channels, alpha) = match info.color_type {
            png::ColorType::Grayscale => (1, false),
            png::ColorType::GrayscaleAlpha => (2, true),
            png::ColorType::Rgb => (3, false),
            png::ColorType::Rgba => (4, true),
            png::ColorType::Indexed => return Err("indexed PNG not expanded".into()),
        };
        buf.truncate(info.buffer_size());
        let (w, h) = (info.width as usize, info.height as usize);
        let line = info.line_size;
        let mut pix = Vec::with_capacity(w * h * channels);
        for r in 0..h {
            pix.extend_from_slice(
                buf.get(r * line..r * line + w * channels)
                    .ok_or("short PNG row")?,
            );
        }
        return Ok(Image {
            w,
            h,
            channels,
            alpha,
            pix,
        });
    }
    Err("neither a P5 PGM nor a PNG".into())
}

/// Converts an image to an occupancy array with ROS1 map_server's `image_loader.cpp` rules: channel
/// average (alpha included in trinary mode, as map_server does), `negate`, `occ = (255 - avg) / 255`,
/// `occ > occupied_thresh` -> 100, `occ < free_thresh` -> 0, else -1 (trinary) or `1 + 98 * ratio` (scale);
/// raw copies the average. Rows are flipped so row 0 = min y.
fn image_to_array(img: &Image, meta: &MapMetadata) -> OccupancyArray {
    let (w, h, n) = (img.w, img.h, img.channels);
    let avg_channels = if meta.mode == LoadMode::Trinary || !img.alpha {
        n
    } else {
        n - 1
    };
    let mut data = vec![-1i8; w * h];
    for j in 0..h {
        for i in 0..w {
            let Some(p) = img.pix.get((j * w + i) * n..(j * w + i + 1) * n) else {
                continue;
            };
            let sum: u32 = p.iter().take(avg_channels).map(|&b| u32::from(b)).sum();
            let mut avg = f64::from(sum) / avg_channels as f64;
            let value: i8 = if meta.mode == LoadMode::Raw {
                avg as u8 as i8
            } else {
                if meta.negate {
                    avg = 255.0 - avg;
                }
                let occ = (255.0 - avg) / 255.0;
                let alpha = if img.alpha {
                    f64::from(p[n - 1]) / 255.0
                } else {
                    1.0
                };
                if occ > meta.occupied_thresh {
                    100
                } else if occ < meta.free_thresh {
                    0
                } else if meta.mode == LoadMode::Trinary || alpha < 1.0 {
                    -1
                } else {
                    let ratio = (occ - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh);
                    (1.0 + 98.0 * ratio) as u8 as i8
                }
            };
            if let Some(d) = data.get_mut((h - j - 1) * w + i) {
                *d = value;
            }
        }
    }
    OccupancyArray {
        width: w as u32,
        height: h as u32,
        resolution_m: meta.resolution_m,
        origin_x_m: meta.origin[0],
        origin_y_m: meta.origin[1],
        data,
    }
}

/// Loads a map the way ROS1 `map_server` does: the YAML, then its image (resolved relative to the YAML's
/// folder unless absolute), P5 PGM or PNG.
pub fn load_map(yaml_path: &Path) -> Result<(MapMetadata, OccupancyArray), LoadError> {
    let text = std::fs::read_to_string(yaml_path).map_err(|source| LoadError::Io {
        path: yaml_path.to_path_buf(),
        source,
    })?;
    let meta = parse_map_yaml(&text, yaml_path)?;
    let img_path = {
        let p = Path::new(&meta.image);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            yaml_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    };
    let bytes = std::fs::read(&img_path).map_err(|source| LoadError::Io {
        path: img_path.clone(),
        source,
    })?;
    let img = decode_image(&bytes).map_err(|msg| LoadError::Image {
        path: img_path.clone(),
        msg,
    })?;
    let arr = image_to_array(&img, &meta);
    Ok((meta, arr))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn g3_matches_printf() {
        assert_eq!(fmt_g3(0.05), "0.05");
        assert_eq!(fmt_g3(-1.225), "-1.23"); // %.3g of the double nearest -1.225 (-1.2250000000000000888)
        assert_eq!(fmt_g3(-12.34), "-12.3");
        assert_eq!(fmt_g3(123.4), "123");
        assert_eq!(fmt_g3(1234.5), "1.23e+03");
        assert_eq!(fmt_g3(0.00012), "0.00012");
        assert_eq!(fmt_g3(0.000012), "1.2e-05");
        assert_eq!(fmt_g3(0.65), "0.65");
        assert_eq!(fmt_g3(0.0), "0");
        assert_eq!(fmt_g3(100.0), "100");
    }

    fn small() -> OccupancyArray {
        OccupancyArray {
            width: 3,
            height: 2,
            resolution_m: 0.05,
            origin_x_m: -1.0,
            origin_y_m: 2.5,
            data: vec![100, 0, -1, 30, 70, 25],
        }
    }

    #[test]
    fn ros1_pgm_and_yaml_bytes() {
        let m = small();
        let pgm = map_saver_pgm(&m, MapSaverFlavor::Ros1);
        let header = b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n3 2\n255\n";
        assert_eq!(&pgm[..header.len()], header);
        // first row = max y = data row 1: 30 -> 205, 70 -> 0, 25 -> 254; then row 0
        assert_eq!(&pgm[header.len()..], &[205, 0, 254, 0, 254, 205]);
        let y = map_saver_yaml(&m, "map.pgm", MapSaverFlavor::Ros1);
        assert_eq!(
            y,
            "image: map.pgm\nresolution: 0.050000\norigin: [-1.000000, 2.500000, 0.000000]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\n"
        );
        let y = map_saver_yaml(&m, "map.pgm", MapSaverFlavor::nav2_default());
        assert_eq!(
            y,
            "image: map.pgm\nmode: trinary\nresolution: 0.05\norigin: [-1, 2.5, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25"
        );
        let nav2 = map_saver_pixels(&m, MapSaverFlavor::nav2_default());
        assert_eq!(nav2, vec![205, 0, 254, 0, 254, 205]);
    }

    #[test]
    fn pgm_parser_rejects_garbage() {
        assert!(parse_pgm(b"P6\n1 1\n255\n\0\0\0").is_err());
        assert!(parse_pgm(b"P5\n2 2\n255\n\0").is_err());
        assert!(parse_pgm(b"P5\n").is_err());
        assert_eq!(parse_pgm(b"P5\n# c\n1 1\n255\n\x07").unwrap(), (1, 1, vec![7]));
    }

    #[test]
    fn yaml_errors_name_line_and_key() {
        let p = Path::new("m.yaml");
        let e = parse_map_yaml("image: a.pgm\nresolution: abc\n", p).unwrap_err();
        assert!(matches!(e, LoadError::Yaml { line: 2, .. }), "{e}");
        let e = parse_map_yaml(
            "image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n",
            p,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MissingKey {
                    key: "occupied_thresh",
                    ..
                }
            ),
            "{e}"
        );
        let e = parse_map_yaml("image: a.pgm\norigin: [0, 0]\n", p).unwrap_err();
        assert!(matches!(e, LoadError::Yaml { line: 2, .. }), "{e}");
    }
}
