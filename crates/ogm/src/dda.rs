//! 2D Amanatides-Woo ray traversal, a transcription of OctoMap's `computeRayKeys` (z = 0) with the same
//! float/double mix, so it visits exactly the cells OctoMap visits.

/// Cell key of a coordinate: `floor(coord / res)` computed as OctoMap's `coordToKey` does
/// (`floor(resolution_factor * coordinate)` with `resolution_factor = 1 / res` in double).
#[inline(always)]
pub(crate) fn key(inv_res: f64, coord: f64) -> i32 {
    (inv_res * coord).floor() as i32
}

/// State of one ray traversal. The origin cell is visited first (it counts as free); the end cell is
/// never visited; traversal also stops when the next border lies beyond the ray's length.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dda {
    pub cx: i32,
    pub cy: i32,
    pub stx: i32,
    pub sty: i32,
    pub tmx: f64,
    pub tmy: f64,
    pub tdx: f64,
    pub tdy: f64,
    pub kex: i32,
    pub key_: i32,
    pub length: f64,
}

impl Dda {
    /// Starts a ray from `(ox, oy)` to `(ex, ey)`. `None` when both lie in the same cell (nothing to visit).
    #[inline(always)]
    pub fn new(ox: f32, oy: f32, ex: f32, ey: f32, res: f64, inv_res: f64) -> Option<Dda> {
        let kox = key(inv_res, f64::from(ox));
        let koy = key(inv_res, f64::from(oy));
        let kex = key(inv_res, f64::from(ex));
        let key_ = key(inv_res, f64::from(ey));
        if kex == kox && key_ == koy {
            return None;
        }
        let dx = ex - ox;
        let dy = ey - oy;
        let length = f64::from(dx * dx + dy * dy).sqrt() as f32;
        if !(length > 0.0 && length.is_finite()) {
            return None;
        }
        let ddx = dx / length;
        let ddy = dy / length;
        let stx = if ddx > 0.0 {
            1
        } else if ddx < 0.0 {
            -1
        } else {
            0
        };
        let sty = if ddy > 0.0 {
            1
        } else if ddy < 0.0 {
            -1
        } else {
            0
        };
        let big = f64::MAX;
        let (mut tmx, mut tmy, mut tdx, mut tdy) = (big, big, big, big);
        if stx != 0 {
            let mut b = (f64::from(kox) + 0.5) * res;
            b += f64::from((f64::from(stx) * res * 0.5) as f32);
            tmx = (b - f64::from(ox)) / f64::from(ddx);
            tdx = res / f64::from(ddx.abs());
        }
        if sty != 0 {
            let mut b = (f64::from(koy) + 0.5) * res;
            b += f64::from((f64::from(sty) * res * 0.5) as f32);
            tmy = (b - f64::from(oy)) / f64::from(ddy);
            tdy = res / f64::from(ddy.abs());
        }
        Some(Dda {
            cx: kox,
            cy: koy,
            stx,
            sty,
            tmx,
            tmy,
            tdx,
            tdy,
            kex,
            key_,
            length: f64::from(length),
        })
    }

    /// Steps to the next cell. `Some(true)` if it stepped along x, `Some(false)` along y (the new cell is
    /// `(cx, cy)` and is to be visited); `None` when the ray is done.
    #[inline(always)]
    pub fn advance(&mut self) -> Option<bool> {
        let along_x = self.tmx < self.tmy;
        if along_x {
            self.cx += self.stx;
            self.tmx += self.tdx;
        } else {
            self.cy += self.sty;
            self.tmy += self.tdy;
        }
        if self.cx == self.kex && self.cy == self.key_ {
            return None;
        }
        let dist = if self.tmy < self.tmx { self.tmy } else { self.tmx };
        if dist > self.length {
            return None;
        }
        Some(along_x)
    }
}

/// All cells a ray visits, origin first (for tests and slow paths).
#[cfg(test)]
pub(crate) fn ray_cells(ox: f32, oy: f32, ex: f32, ey: f32, res: f64) -> Vec<(i32, i32)> {
    let inv_res = 1.0 / res;
    let mut out = Vec::new();
    if let Some(mut d) = Dda::new(ox, oy, ex, ey, res, inv_res) {
        out.push((d.cx, d.cy));
        while d.advance().is_some() {
            out.push((d.cx, d.cy));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Does the segment a-b pass through the square [x0,x1]x[y0,y1]? (Liang-Barsky clipping in f64.)
    fn seg_hits_box(a: (f64, f64), b: (f64, f64), x0: f64, y0: f64, x1: f64, y1: f64) -> bool {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let mut t0 = 0.0f64;
        let mut t1 = 1.0f64;
        for (p, q) in [(-dx, a.0 - x0), (dx, x1 - a.0), (-dy, a.1 - y0), (dy, y1 - a.1)] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        t0 <= t1
    }

    fn check_against_brute_force(o: (f32, f32), e: (f32, f32), res: f64) {
        let cells = ray_cells(o.0, o.1, e.0, e.1, res);
        let inv = 1.0 / res;
        let ko = (key(inv, f64::from(o.0)), key(inv, f64::from(o.1)));
        let ke = (key(inv, f64::from(e.0)), key(inv, f64::from(e.1)));
        if ko == ke {
            assert!(cells.is_empty());
            return;
        }
        assert_eq!(cells[0], ko, "origin cell first");
        assert!(!cells.contains(&ke), "end cell excluded");
        // consecutive cells are 4-neighbours, no repeats
        for w in cells.windows(2) {
            assert_eq!((w[0].0 - w[1].0).abs() + (w[0].1 - w[1].1).abs(), 1, "{cells:?}");
        }
        let mut sorted = cells.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), cells.len(), "no cell visited twice");
        let a = (f64::from(o.0), f64::from(o.1));
        let b = (f64::from(e.0), f64::from(e.1));
        let eps = 1e-5 * res.max(1.0);
        // every visited cell touches the segment (with a tolerance for float rounding)
        for &(kx, ky) in &cells {
            let (x0, y0) = (f64::from(kx) * res, f64::from(ky) * res);
            assert!(
                seg_hits_box(a, b, x0 - eps, y0 - eps, x0 + res + eps, y0 + res + eps),
                "cell {kx},{ky} not on segment {a:?}-{b:?}"
            );
        }
        // every cell the segment clearly crosses (shrunken box) is visited, except the end cell
        let (kx0, kx1) = (ko.0.min(ke.0), ko.0.max(ke.0));
        let (ky0, ky1) = (ko.1.min(ke.1), ko.1.max(ke.1));
        for kx in kx0..=kx1 {
            for ky in ky0..=ky1 {
                if (kx, ky) == ke {
                    continue;
                }
                let (x0, y0) = (f64::from(kx) * res, f64::from(ky) * res);
                let e2 = 1e-4 * res;
                if seg_hits_box(a, b, x0 + e2, y0 + e2, x0 + res - e2, y0 + res - e2) {
                    assert!(
                        cells.contains(&(kx, ky)),
                        "missed cell {kx},{ky} on {a:?}-{b:?}: {cells:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn axis_aligned_and_diagonal_rays() {
        check_against_brute_force((0.01, 0.01), (0.49, 0.01), 0.05);
        check_against_brute_force((0.01, 0.01), (0.01, -0.49), 0.05);
        check_against_brute_force((0.01, 0.02), (1.0, 0.77), 0.05);
        check_against_brute_force((-0.33, 0.2), (-2.0, -1.7), 0.02);
        assert_eq!(ray_cells(0.01, 0.01, 0.02, 0.02, 0.05), vec![]);
        assert_eq!(
            ray_cells(0.01, 0.01, 0.16, 0.01, 0.05),
            vec![(0, 0), (1, 0), (2, 0)]
        );
    }

    proptest! {
        #[test]
        fn dda_matches_brute_force(ox in -3.0f32..3.0, oy in -3.0f32..3.0, ex in -3.0f32..3.0,
                                   ey in -3.0f32..3.0, res_i in 0usize..4) {
            let res = [0.02, 0.05, 0.1, 0.2][res_i];
            check_against_brute_force((ox, oy), (ex, ey), res);
        }
    }
}
