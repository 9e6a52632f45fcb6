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

/// A [`Dda`] walk decomposed into runs along its major axis (the axis with the shorter border spacing).
///
/// Let `A_k` be the ray parameter of the k-th major-axis border (`A_0 = tm` of that axis, then `+ td`
/// each step, summed in f64 as [`Dda::advance`] does) and `B_j` the minor one. The walk takes a major
/// step while `A_k < B_j` (x major) or `A_k <= B_j` (y major; ties step y, as `tmx < tmy` does). So
/// after `b` minor steps the walk has taken `m_b = #{k : A_k before B_b}` major steps before its next
/// minor step: row `b` of the walk covers the major offsets `m_(b-1) ..= m_b` (`m_(-1) = 0`), cell
/// `(a, b)` is visited at step `a + b`, and the walk visits `visits` cells in all.
///
/// The counts are computed in closed form (`A_0 + k td`) instead of by repeated addition. That is
/// exact whenever no `A_k` lies within `tol` of the `B_j` (or the length) it is compared with, `tol`
/// bounding the rounding drift of the repeated sums: each count is checked against that margin, and a
/// ray with a near tie (an exact diagonal, say) gets `None` and is walked step by step instead.
///
/// The grid uses `visits` to walk a ray with a plain counter instead of the per-step end-cell and
/// length tests; the row decomposition is what makes the count exact (and is tested cell by cell
/// against the DDA).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Runs {
    /// `true` if x is the major axis.
    #[cfg_attr(not(test), allow(dead_code))]
    pub major_x: bool,
    /// Step direction along the major and the minor axis (the minor one may be 0).
    #[cfg_attr(not(test), allow(dead_code))]
    pub st_major: i32,
    pub st_minor: i32,
    /// Number of cells the walk visits (origin included), at least 1.
    pub visits: i64,
    a0: f64,
    tda: f64,
    inv_tda: f64,
    b0: f64,
    tdb: f64,
    tol: f64,
}

/// `2^-51`: twice f64's unit roundoff, the slack factor of [`Runs`]' margin.
const DRIFT: f64 = 1.0 / (1u64 << 51) as f64;

impl Runs {
    /// The run decomposition of a fresh walk `d`, `None` if a near tie makes the closed form unsafe.
    pub fn new(d: &Dda) -> Option<Runs> {
        let x_major = d.tdx <= d.tdy;
        let (a0, tda, b0, tdb, st_major, st_minor, da, db) = if x_major {
            (
                d.tmx,
                d.tdx,
                d.tmy,
                d.tdy,
                d.stx,
                d.sty,
                d.kex - d.cx,
                d.key_ - d.cy,
            )
        } else {
            (
                d.tmy,
                d.tdy,
                d.tmx,
                d.tdx,
                d.sty,
                d.stx,
                d.key_ - d.cy,
                d.kex - d.cx,
            )
        };
        if st_major == 0 || !(tda > 0.0 && tda.is_finite() && a0.is_finite()) {
            return None;
        }
        let minor = st_minor != 0;
        if minor && !(tdb > 0.0 && tdb.is_finite() && b0.is_finite()) {
            return None;
        }
        let length = d.length;
        let tdb_f = if minor { tdb } else { 0.0 };
        let t_max = length.abs() + 4.0 * (tda + tdb_f) + a0.abs() + if minor { b0.abs() } else { 0.0 };
        let terms = t_max / tda + if minor { t_max / tdb } else { 0.0 } + 16.0;
        if terms.is_nan() || terms >= 1e12 {
            return None;
        }
        let mut r = Runs {
            major_x: x_major,
            st_major,
            st_minor,
            visits: 1,
            a0,
            tda,
            inv_tda: 1.0 / tda,
            b0,
            tdb,
            tol: terms * t_max * DRIFT,
        };
        // Guard: the walk stops after step s once its next border lies beyond the length, so it visits
        // max(C, 1) cells, C = number of borders at or before the length.
        let ca = count_before(a0, tda, 1.0 / tda, length, r.tol)?;
        let cb = if minor {
            count_before(b0, tdb, 1.0 / tdb, length, r.tol)?
        } else {
            0
        };
        let guard = (ca + cb).max(1);
        // End cell: reached at step n = |da| + |db| iff row |db| covers major offset |da|.
        let (da, db) = (i64::from(da.abs()), i64::from(db.abs()));
        let n = da + db;
        r.visits = guard;
        if n <= guard {
            let lo = if db == 0 { 0 } else { r.row_end(db - 1)? };
            let hi = r.row_end(db)?;
            if lo <= da && da <= hi {
                r.visits = n;
            }
        }
        Some(r)
    }

    /// `m_b`: the number of major steps taken before minor step `b + 1` (`i64::MAX` if the ray has no
    /// minor steps), `None` on a near tie.
    #[inline(always)]
    pub fn row_end(&self, b: i64) -> Option<i64> {
        if self.st_minor == 0 {
            return Some(i64::MAX);
        }
        let v = self.b0 + b as f64 * self.tdb;
        count_before(self.a0, self.tda, self.inv_tda, v, self.tol)
    }
}

/// `#{k >= 0 : a0 + k td < v}` (equal to the `<=` count), `None` if some term lies within `tol` of `v`.
/// `inv_td` is `1 / td` (only used for the first guess, which is then checked).
#[inline(always)]
fn count_before(a0: f64, td: f64, inv_td: f64, v: f64, tol: f64) -> Option<i64> {
    // For v > a0 the count is ceil((v - a0) / td) >= 1: guess it by truncation (right unless the
    // quotient is within rounding of an integer, which the margin check below rejects), then check.
    let e = ((v - a0) * inv_td) as i64 + 1;
    let below = a0 + (e - 1) as f64 * td;
    let above = below + td;
    if (below < v - tol) & (above > v + tol) & (e >= 1) {
        return Some(e);
    }
    count_before_slow(a0, td, v, tol)
}

#[cold]
#[inline(never)]
fn count_before_slow(a0: f64, td: f64, v: f64, tol: f64) -> Option<i64> {
    if a0 > v + tol {
        return Some(0);
    }
    if a0 >= v - tol {
        return None;
    }
    let mut e = (((v - a0) / td) as i64 + 1).max(1);
    for _ in 0..4 {
        let below = a0 + (e - 1) as f64 * td;
        let above = below + td;
        if below < v - tol && above > v + tol {
            return Some(e);
        }
        if above < v - tol {
            e += 1;
        } else if below > v + tol && e > 1 {
            e -= 1;
        } else {
            return None;
        }
    }
    None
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

    /// The cells of a [`Runs`] decomposition, walked row by row (`None` where it declines).
    fn run_cells(ox: f32, oy: f32, ex: f32, ey: f32, res: f64) -> Option<Vec<(i32, i32)>> {
        let d = Dda::new(ox, oy, ex, ey, res, 1.0 / res)?;
        let r = Runs::new(&d)?;
        let mut out = Vec::new();
        let (mut a, mut b) = (0i64, 0i64);
        let mut prev = 0i64;
        'rows: loop {
            let m = r.row_end(b)?;
            assert!(m >= prev, "row ends decrease");
            for aa in prev.max(a)..=m {
                if out.len() as i64 == r.visits {
                    break 'rows;
                }
                a = aa;
                let (da, db) = (a as i32 * r.st_major, b as i32 * r.st_minor);
                out.push(if r.major_x {
                    (d.cx + da, d.cy + db)
                } else {
                    (d.cx + db, d.cy + da)
                });
            }
            if out.len() as i64 == r.visits {
                break;
            }
            prev = m;
            b += 1;
        }
        Some(out)
    }

    fn check_runs(o: (f32, f32), e: (f32, f32), res: f64) -> bool {
        let want = ray_cells(o.0, o.1, e.0, e.1, res);
        match run_cells(o.0, o.1, e.0, e.1, res) {
            Some(got) => {
                assert_eq!(got, want, "runs differ from the DDA on {o:?}-{e:?} at {res}");
                true
            }
            None => false,
        }
    }

    #[test]
    fn runs_match_the_dda_and_decline_exact_ties() {
        assert!(check_runs((0.01, 0.01), (0.49, 0.01), 0.05));
        assert!(check_runs((0.01, 0.01), (0.01, -0.49), 0.05));
        assert!(check_runs((0.01, 0.02), (1.0, 0.77), 0.05));
        assert!(check_runs((-0.33, 0.2), (-2.0, -1.7), 0.02));
        assert!(check_runs((0.013, 0.007), (15.3, -3.1), 0.02));
        // An exact diagonal through cell corners ties at every step: declined, never wrong.
        assert!(!check_runs((0.0, 0.0), (1.0, 1.0), 0.05));
        // Many rays of a scan: nearly all take the closed form.
        let mut taken = 0;
        for i in 0..720 {
            let a = f64::from(i) * std::f64::consts::TAU / 720.0 + 0.001;
            let e = ((0.003 + 7.0 * a.cos()) as f32, (-0.011 + 7.0 * a.sin()) as f32);
            taken += usize::from(check_runs((0.003, -0.011), e, 0.02));
        }
        assert!(taken >= 700, "only {taken} of 720 rays took the closed form");
    }

    proptest! {
        #[test]
        fn dda_matches_brute_force(ox in -3.0f32..3.0, oy in -3.0f32..3.0, ex in -3.0f32..3.0,
                                   ey in -3.0f32..3.0, res_i in 0usize..4) {
            let res = [0.02, 0.05, 0.1, 0.2][res_i];
            check_against_brute_force((ox, oy), (ex, ey), res);
            check_runs((ox, oy), (ex, ey), res);
        }
    }
}
