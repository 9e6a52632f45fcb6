//! Many OctoMap-model scans at once, the ray walks shared with a second thread.
//!
//! [`OccupancyGrid::insert_scans_octomap`] gives exactly the map (and the per-scan statistics) of calling
//! [`OccupancyGrid::insert_scan_octomap`] on each scan in turn, bit for bit, whatever the thread count.
//!
//! How: a walker thread runs ahead of the caller's thread and does the pure geometry of part of every
//! scan's rays. It casts them with the same DDA and writes each ray's cells as per-tile segments of
//! tile-local indices (it never touches the grid). The caller's thread owns the grid. For
//! each scan, in order, it marks the occupied end cells, walks the rest of the rays itself (the serial
//! path's fused walk) and then applies the walker's stream with the same stamp test, so every cell still
//! gets at most one update per scan and occupied still wins. Within a scan the order of the updates does
//! not matter (each cell is updated once); across scans the caller applies them in scan order, so the
//! clamping sees the same sequence as the serial path.
//!
//! Scans are claimed one at a time from a shared counter. If the caller reaches a scan the walker has
//! not claimed yet (the walker is behind, or not running at all on a loaded machine), the caller claims
//! it and inserts it alone; if the walker has claimed it but not delivered it within a few tens of
//! microseconds (about one scan's work), the caller inserts it alone too and drops the walker's stream
//! when it comes. So the caller never sleeps on the walker: at worst it runs at the serial speed.
//!
//! Which rays the walker takes only changes who computes them, never the result: its share adapts (it
//! grows while the walker is ahead of the caller and shrinks while the caller has to wait or steal).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use crate::dda::{Dda, Runs};
use crate::grid::{
    InsertStats, OccupancyGrid, STREAM_MARK, STREAM_RAY, TILE_MASK, TILE_SIZE, coord_ok, ray_end,
    rejected_origin, worker_takes,
};

/// One scan for [`OccupancyGrid::insert_scans_octomap`]: the sensor origin and the points, in the map
/// frame (as for [`OccupancyGrid::insert_scan_octomap`]).
#[derive(Debug, Clone, Copy)]
pub struct OctomapScan<'a> {
    /// Sensor origin (x, y), metres.
    pub origin_xy: [f32; 2],
    /// End points (x, y), metres.
    pub points_xy: &'a [[f32; 2]],
}

/// Scans the walker may run ahead of the caller (about 0.5 ms of work at 2 cm).
const QUEUE_DEPTH: usize = 16;
/// The walker's initial share of the rays, in 1/64 (it adapts from there).
const INITIAL_SHARE: u32 = 48;

/// The walker's work on one scan.
struct Streamed {
    /// Index of the scan.
    scan: usize,
    /// The share of the rays the walker took (in 1/64, [`worker_takes`]).
    share: u32,
    /// The cell streams of those rays, one after the other.
    stream: Stream,
}

/// What the two threads share besides the channels.
struct Shared {
    /// Scans `0..claimed` are taken (by the walker, or by the caller that inserts them alone).
    claimed: AtomicUsize,
    /// Set by the caller when it had to wait for, or steal from, the walker.
    caller_short: AtomicBool,
}

impl OccupancyGrid {
    /// Inserts `scans` in order, as [`Self::insert_scan_octomap`] with the same `max_range_m` would one
    /// after the other, and returns each scan's statistics. `threads` <= 1 runs on the caller's thread
    /// alone; 2 or more shares the ray walks with one walker thread (more are not used: the work is
    /// split between the walker and the caller). The map is bit-identical either way.
    pub fn insert_scans_octomap(
        &mut self,
        scans: &[OctomapScan<'_>],
        max_range_m: Option<f64>,
        threads: usize,
    ) -> Vec<InsertStats> {
        if threads <= 1 || scans.len() < 2 {
            return scans
                .iter()
                .map(|s| self.insert_scan_octomap(s.origin_xy, s.points_xy, max_range_m))
                .collect();
        }
        self.insert_scans_shared(scans, max_range_m, CALLER_PATIENCE)
    }

    /// [`Self::insert_scans_octomap`] with the walker thread, the caller waiting at most `patience` for
    /// a scan the walker has claimed.
    fn insert_scans_shared(
        &mut self,
        scans: &[OctomapScan<'_>],
        max_range_m: Option<f64>,
        patience: Duration,
    ) -> Vec<InsertStats> {
        let maxrange = max_range_m.filter(|m| *m >= 0.0);
        let (res, inv_res) = (self.resolution_m(), 1.0 / self.resolution_m());
        let (to_main, from_worker) = sync_channel::<Streamed>(QUEUE_DEPTH);
        let (to_worker, recycled) = sync_channel::<Stream>(QUEUE_DEPTH + 2);
        let shared = Shared {
            claimed: AtomicUsize::new(0),
            caller_short: AtomicBool::new(false),
        };
        let mut out = Vec::with_capacity(scans.len());
        std::thread::scope(|sc| {
            let sh = &shared;
            sc.spawn(move || walker(scans, maxrange, res, inv_res, &to_main, &recycled, sh));
            let mut pending = None;
            for (k, s) in scans.iter().enumerate() {
                match stream_for(k, &from_worker, &mut pending, &shared, &to_worker, patience) {
                    Some(msg) => {
                        out.push(self.insert_shared(s, maxrange, msg.share, msg.stream.as_slice()));
                        // The walker may have finished and dropped its end: nothing to recycle then.
                        let _ = to_worker.try_send(msg.stream);
                    }
                    None => {
                        // The walker is behind (or not running): insert the scan alone rather than wait.
                        shared.caller_short.store(true, Ordering::Relaxed);
                        out.push(self.insert_scan_octomap(s.origin_xy, s.points_xy, max_range_m));
                    }
                }
            }
            drop(from_worker);
        });
        out
    }

    /// One scan whose rays `i` with `worker_takes(i, share)` come as the walker's `stream`.
    fn insert_shared(
        &mut self,
        s: &OctomapScan<'_>,
        maxrange: Option<f64>,
        share: u32,
        stream: &[u16],
    ) -> InsertStats {
        let Some(mut scan) = self.scan_begin(s.origin_xy, s.points_xy, maxrange) else {
            return rejected_origin(s.points_xy.len());
        };
        scan.free_updates += self.clear_rays(&scan, s.origin_xy, s.points_xy, maxrange, share);
        scan.free_updates += self.apply_stream(&scan, stream);
        self.scan_finish(scan)
    }
}

/// The walker thread: claims scans in order and streams its share of each one's rays, until all are
/// claimed or the caller hangs up.
fn walker(
    scans: &[OctomapScan<'_>],
    maxrange: Option<f64>,
    res: f64,
    inv_res: f64,
    to_main: &SyncSender<Streamed>,
    recycled: &Receiver<Stream>,
    sh: &Shared,
) {
    let mut share = INITIAL_SHARE;
    loop {
        let k = sh.claimed.fetch_add(1, Ordering::AcqRel);
        let Some(s) = scans.get(k) else {
            return;
        };
        if sh.caller_short.swap(false, Ordering::Relaxed) {
            share = share.saturating_sub(2);
        }
        let mut stream = recycled.try_recv().unwrap_or_default();
        stream.clear();
        stream_scan(s, maxrange, res, inv_res, share, &mut stream);
        let msg = Streamed {
            scan: k,
            share,
            stream,
        };
        match send_spinning(to_main, msg) {
            Sent::Now => {}
            // Ahead of the caller: take more of the work from the next scan on.
            Sent::AfterWait => share = (share + 1).min(64),
            Sent::HungUp => return,
        }
    }
}

/// How long a thread that finds the queue empty (or full) spins before it yields, and how long it keeps
/// yielding before it sleeps. A sleeping thread takes tens of microseconds to wake on a virtual machine,
/// and a hand-off comes about every 35 µs (one scan at 2 cm); yielding lets the other thread run when both share one CPU
/// (a loaded machine).
const SPIN_LIMIT: Duration = Duration::from_micros(20);
const YIELD_LIMIT: Duration = Duration::from_micros(300);

/// One wait step: spin while young, then yield; `false` once it is time to sleep.
fn wait_step(t0: Instant) -> bool {
    let t = t0.elapsed();
    if t < SPIN_LIMIT {
        for _ in 0..64 {
            std::hint::spin_loop();
        }
        true
    } else if t < YIELD_LIMIT {
        std::thread::yield_now();
        true
    } else {
        false
    }
}

/// How long the caller waits for the walker to finish the scan it needs before it inserts that scan
/// alone (one scan's share takes the walker about 20 µs at 2 cm; the caller alone, about 30 µs).
const CALLER_PATIENCE: Duration = Duration::from_micros(25);

/// The walker's stream of scan `k`, or `None` if the caller is to insert scan `k` alone: the walker has
/// not claimed it (it is behind; the caller claims it), or has not delivered it within
/// `patience` ([`CALLER_PATIENCE`]; its message then comes later and is dropped here, as are those of earlier scans
/// the caller inserted alone). The caller never sleeps on the walker.
fn stream_for(
    k: usize,
    rx: &Receiver<Streamed>,
    pending: &mut Option<Streamed>,
    sh: &Shared,
    recycle: &SyncSender<Stream>,
    patience: Duration,
) -> Option<Streamed> {
    let mut since: Option<Instant> = None;
    loop {
        match pending.take().or_else(|| rx.try_recv().ok()) {
            Some(m) if m.scan < k => {
                let _ = recycle.try_send(m.stream);
            }
            Some(m) if m.scan == k => return Some(m),
            Some(m) => {
                // Not reachable (the walker claims and sends in order); stay correct regardless.
                *pending = Some(m);
                return None;
            }
            None => match since {
                None => {
                    if sh
                        .claimed
                        .compare_exchange(k, k + 1, Ordering::AcqRel, Ordering::Acquire)
                        .is_ok()
                    {
                        return None;
                    }
                    since = Some(Instant::now());
                }
                Some(t0) if t0.elapsed() > patience => return None,
                Some(_) => {
                    for _ in 0..32 {
                        std::hint::spin_loop();
                    }
                }
            },
        }
    }
}

enum Sent {
    Now,
    AfterWait,
    HungUp,
}

/// Sends a message, spinning a little before sleeping while the queue is full.
fn send_spinning(tx: &SyncSender<Streamed>, msg: Streamed) -> Sent {
    let mut b = match tx.try_send(msg) {
        Ok(()) => return Sent::Now,
        Err(TrySendError::Disconnected(_)) => return Sent::HungUp,
        Err(TrySendError::Full(b)) => b,
    };
    let t0 = Instant::now();
    loop {
        let go_on = wait_step(t0);
        b = match tx.try_send(b) {
            Ok(()) => return Sent::AfterWait,
            Err(TrySendError::Disconnected(_)) => return Sent::HungUp,
            Err(TrySendError::Full(b)) if !go_on => {
                return if tx.send(b).is_ok() {
                    Sent::AfterWait
                } else {
                    Sent::HungUp
                };
            }
            Err(TrySendError::Full(b)) => b,
        };
    }
}

/// Appends the streams of scan `s`'s rays `i` with `worker_takes(i, share)` to `out` (nothing if the
/// origin is rejected, as the grid then skips the scan).
fn stream_scan(
    s: &OctomapScan<'_>,
    maxrange: Option<f64>,
    res: f64,
    inv_res: f64,
    share: u32,
    out: &mut Stream,
) {
    let [ox, oy] = s.origin_xy;
    if !(coord_ok(ox) && coord_ok(oy)) {
        return;
    }
    for (i, &p) in s.points_xy.iter().enumerate() {
        if !worker_takes(i, share) {
            continue;
        }
        let Some([ex, ey]) = ray_end(s.origin_xy, p, maxrange) else {
            continue;
        };
        if let Some(dda) = Dda::new(ox, oy, ex, ey, res, inv_res) {
            stream_ray(&dda, out);
        }
    }
}

/// A growable buffer of stream entries that is written through a slice (the walk's stores then need no
/// capacity check or length update in memory): `buf[..len]` is the stream, the rest is spare room.
#[derive(Default)]
pub(crate) struct Stream {
    buf: Vec<u16>,
    len: usize,
}

impl Stream {
    pub(crate) fn clear(&mut self) {
        self.len = 0;
    }

    pub(crate) fn as_slice(&self) -> &[u16] {
        &self.buf[..self.len]
    }

    /// Room for at least `n` more entries.
    fn room(&mut self, n: usize) -> &mut [u16] {
        let need = self.len + n;
        if self.buf.len() < need {
            self.buf.resize(need.max(2 * self.buf.len()), 0);
        }
        &mut self.buf[self.len..]
    }

    fn push(&mut self, v: u16) {
        self.room(1)[0] = v;
        self.len += 1;
    }

    /// Starts a segment with header `mark`; returns the index of its count slot.
    fn open(&mut self, mark: u16) -> usize {
        self.push(mark);
        self.push(0);
        self.len - 1
    }

    /// Ends the segment whose count slot is `seg`.
    fn close(&mut self, seg: usize) {
        self.buf[seg] = (self.len - seg - 1) as u16;
    }
}

/// The cells of one ray, as `OccupancyGrid::clear_ray_counted` visits them, as segments (see
/// `STREAM_MARK`): one per tile the ray passes, the first headed [`STREAM_RAY`], the others headed by
/// their crossing.
#[inline(never)]
pub(crate) fn stream_ray(dda: &Dda, out: &mut Stream) {
    let Some(runs) = Runs::new(dda) else {
        return stream_ray_exact(dda, out);
    };
    let Dda {
        cx,
        cy,
        stx,
        sty,
        mut tmx,
        mut tmy,
        tdx,
        tdy,
        ..
    } = *dda;
    let (mut lx, mut ly) = (cx & TILE_MASK, cy & TILE_MASK);
    let visits = runs.visits.max(1) as usize;
    // A monotone walk of `visits` cells crosses at most `visits / 64 + 2` tile borders, each one a
    // 2-entry header.
    let buf = out.room(visits + visits / 32 + 8);
    let (mark_x, mark_y) = (
        STREAM_MARK | u16::from(stx < 0),
        STREAM_MARK | 2 | u16::from(sty < 0),
    );
    buf[0] = STREAM_RAY;
    let mut seg = 1usize;
    let mut n = 2usize;
    let mut left = visits;
    loop {
        buf[n] = ((ly << 6) | lx) as u16;
        n += 1;
        left -= 1;
        if left == 0 {
            break;
        }
        if tmx < tmy {
            tmx += tdx;
            lx += stx;
            if lx as u32 >= TILE_SIZE as u32 {
                lx &= TILE_MASK;
                buf[seg] = (n - seg - 1) as u16;
                buf[n] = mark_x;
                seg = n + 1;
                n += 2;
            }
        } else {
            tmy += tdy;
            ly += sty;
            if ly as u32 >= TILE_SIZE as u32 {
                ly &= TILE_MASK;
                buf[seg] = (n - seg - 1) as u16;
                buf[n] = mark_y;
                seg = n + 1;
                n += 2;
            }
        }
    }
    buf[seg] = (n - seg - 1) as u16;
    out.len += n;
}

/// [`stream_ray`] for rays `Runs` declines (near ties): the exact walk with OctoMap's per-step end-cell
/// and length tests, as `OccupancyGrid::clear_ray` does.
#[cold]
#[inline(never)]
fn stream_ray_exact(dda: &Dda, out: &mut Stream) {
    let Dda {
        cx,
        cy,
        stx,
        sty,
        mut tmx,
        mut tmy,
        tdx,
        tdy,
        kex,
        key_,
        length,
    } = *dda;
    let (mut rx, mut ry) = ((kex - cx) * stx, (key_ - cy) * sty);
    let (mut lx, mut ly) = (cx & TILE_MASK, cy & TILE_MASK);
    let (mark_x, mark_y) = (
        STREAM_MARK | u16::from(stx < 0),
        STREAM_MARK | 2 | u16::from(sty < 0),
    );
    let mut seg = out.open(STREAM_RAY);
    loop {
        out.push(((ly << 6) | lx) as u16);
        if tmx < tmy {
            tmx += tdx;
            rx -= 1;
            lx += stx;
            let dist = if tmy < tmx { tmy } else { tmx };
            if ((rx | ry) == 0) | (dist > length) {
                break;
            }
            if lx as u32 >= TILE_SIZE as u32 {
                lx &= TILE_MASK;
                out.close(seg);
                seg = out.open(mark_x);
            }
        } else {
            tmy += tdy;
            ry -= 1;
            ly += sty;
            let dist = if tmy < tmx { tmy } else { tmx };
            if ((rx | ry) == 0) | (dist > length) {
                break;
            }
            if ly as u32 >= TILE_SIZE as u32 {
                ly &= TILE_MASK;
                out.close(seg);
                seg = out.open(mark_y);
            }
        }
    }
    out.close(seg);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dda::{key, ray_cells};
    use proptest::prelude::*;

    /// Decodes a stream of one ray back to global cell keys.
    fn decode(o: (f32, f32), res: f64, stream: &[u16]) -> Vec<(i32, i32)> {
        let inv = 1.0 / res;
        let (kox, koy) = (key(inv, f64::from(o.0)), key(inv, f64::from(o.1)));
        let (mut tx, mut ty) = (kox >> 6, koy >> 6);
        let mut out = Vec::new();
        let mut i = 0;
        while i < stream.len() {
            let (h, n) = (stream[i], usize::from(stream[i + 1]));
            assert!(h & STREAM_MARK != 0, "segment header");
            if h == STREAM_RAY {
                (tx, ty) = (kox >> 6, koy >> 6);
            } else {
                match h & 3 {
                    0 => tx += 1,
                    1 => tx -= 1,
                    2 => ty += 1,
                    _ => ty -= 1,
                }
            }
            for &e in &stream[i + 2..i + 2 + n] {
                assert!(e & STREAM_MARK == 0, "cell entry");
                let (lx, ly) = (i32::from(e) & TILE_MASK, i32::from(e) >> 6);
                out.push(((tx << 6) | lx, (ty << 6) | ly));
            }
            i += 2 + n;
        }
        out
    }

    fn check(o: (f32, f32), e: (f32, f32), res: f64) {
        let want = ray_cells(o.0, o.1, e.0, e.1, res);
        let mut s = Stream::default();
        if let Some(d) = Dda::new(o.0, o.1, e.0, e.1, res, 1.0 / res) {
            stream_ray(&d, &mut s);
            let mut exact = Stream::default();
            stream_ray_exact(&d, &mut exact);
            assert_eq!(decode(o, res, exact.as_slice()), want);
        }
        assert_eq!(decode(o, res, s.as_slice()), want, "{o:?}-{e:?} at {res}");
    }

    #[test]
    fn streams_are_the_dda_cells() {
        check((0.01, 0.01), (0.49, 0.01), 0.05);
        check((0.0, 0.0), (1.0, 1.0), 0.05);
        check((0.013, 0.007), (15.3, -3.1), 0.02);
        check((-0.33, 0.2), (-12.0, 9.7), 0.02);
    }

    #[test]
    fn worker_share_splits_evenly() {
        for share in [0u32, 1, 17, 32, 44, 63, 64] {
            let n = (0..6400).filter(|&i| worker_takes(i, share)).count();
            assert_eq!(n, 100 * share as usize);
        }
    }

    /// Whatever the caller's patience (0: it inserts alone every scan whose stream is not there yet and
    /// drops the stream when it comes; an hour: it always waits), the grid and the statistics are the
    /// serial path's, bit for bit.
    #[test]
    fn any_patience_gives_the_serial_grid() {
        use crate::GridConfig;
        let scans_pts: Vec<([f32; 2], Vec<[f32; 2]>)> = (0..300)
            .map(|k| {
                let o = [0.013 * k as f32 - 1.0, 0.4 * (k as f32 * 0.1).sin()];
                let n = 1 + (k * 7) % 40;
                let pts = (0..n)
                    .map(|i| {
                        let a = (i as f32 * 0.37 + k as f32 * 0.05).sin() * 2.5;
                        let r = 0.3 + ((i * 13 + k) % 17) as f32 * 0.6;
                        [o[0] + r * a.cos(), o[1] + r * a.sin()]
                    })
                    .collect();
                (o, pts)
            })
            .collect();
        let scans: Vec<OctomapScan<'_>> = scans_pts
            .iter()
            .map(|(o, p)| OctomapScan {
                origin_xy: *o,
                points_xy: p,
            })
            .collect();
        let bits = |g: &OccupancyGrid| {
            g.known_cells()
                .map(|c| (c.kx, c.ky, c.logodds.to_bits()))
                .collect::<Vec<_>>()
        };
        for mr in [Some(4.0), None] {
            let mut serial = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
            let s1: Vec<_> = scans
                .iter()
                .map(|s| serial.insert_scan_octomap(s.origin_xy, s.points_xy, mr))
                .collect();
            for patience in [
                Duration::ZERO,
                Duration::from_micros(5),
                Duration::from_secs(3600),
            ] {
                let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
                let s2 = g.insert_scans_shared(&scans, mr, patience);
                assert_eq!(s1, s2, "{patience:?}");
                assert_eq!(bits(&serial), bits(&g), "{patience:?}");
            }
        }
    }

    proptest! {
        #[test]
        fn stream_matches_dda(ox in -9.0f32..9.0, oy in -9.0f32..9.0, ex in -9.0f32..9.0,
                              ey in -9.0f32..9.0, res_i in 0usize..3) {
            check((ox, oy), (ex, ey), [0.02, 0.05, 0.1][res_i]);
        }
    }
}
