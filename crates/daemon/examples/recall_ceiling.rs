//! What the detections themselves allow (developer tool): `recall_ceiling WORLD [MEMBERS] [MIN_HITS] [CELL_M]`
//! (cells of 5 cm unless CELL_M is given; MEMBERS `0` is the nominal model).
//!
//! For each sensor-model member (family 1, noise seed 1) every direct detection (`Source::Surface`) is placed
//! with the true radar pose, and three things are printed:
//! - **the ceiling**: cells with at least MIN_HITS (default 1) such detections are occupied, all else free, and
//!   the scorer scores that map. Its recall bounds any map drawn from detections alone (no wall fit bridging
//!   gaps) with a perfect pose;
//! - **the effective angle bias**: the rotation about the radar that best explains the detections' offsets
//!   from the wall they lie on (least squares over detections within 0.15 m of a wall's interior), overall and
//!   by measured azimuth in 10° bins. It is what the map's walls are turned by, and it differs from the
//!   member's `azimuth_bias_deg` by what the channel phase errors add, which depends on the angle;
//! - **what the Doppler sees of it**: the direction error of a least-squares velocity fit over the direct
//!   detections of the straight frames, plain and with the two sides balanced per 5° of azimuth. This is what an
//!   online boresight estimate from the Doppler velocity can find.
use radarmap::demo::DEMO_RADAR_CFG;
use sim::radar::Source;
use sim::robot::interpolate;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("office");
    let members: Vec<u64> = match args.get(1) {
        Some(s) => s.split(',').filter_map(|t| t.parse().ok()).collect(),
        None => (1..=8).collect(),
    };
    let min_hits: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let world = sim::world::World::load_named(name)?;
    let family = sim::ensemble::SensorFamily::new(1);
    let opts = sim::score::ScoreOptions::default();
    let (lo, hi) = world.bounds();
    let res: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.05);
    let (mut sf, mut sp, mut sr, mut sd) = (0.0, 0.0, 0.0, 0.0);
    for &k in &members {
        let m = family.member(k);
        let varied = m.world(&world);
        let run = sim::offline::generate(&varied, &m.offline_options(1, DEMO_RADAR_CFG))?;
        // map frame = start pose; a box around the world's bounds in the map frame
        let corners = [[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]]
            .map(|p| world.start.inverse_apply(p));
        let minx = corners.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min) - 2.0;
        let miny = corners.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min) - 2.0;
        let maxx = corners.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max) + 2.0;
        let maxy = corners.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max) + 2.0;
        let w = ((maxx - minx) / res).ceil() as u32;
        let h = ((maxy - miny) / res).ceil() as u32;
        let mut hits = vec![0u32; (w * h) as usize];
        // effective rotation of the points about the radar: e = g·δ, least squares
        let (mut seg_sum, mut gg_sum) = (0.0, 0.0);
        // how far behind the wall the direct detections lie (the sum, its square, the count)
        let (mut depth_sum, mut depth_sq, mut depth_n) = (0.0, 0.0, 0usize);
        // the same by measured azimuth, 10° bins from -70°
        let mut bins = [(0.0f64, 0.0f64, 0usize); 14];
        let period_s = run.radar.frame_period_s.max(1e-3);
        let (mut dir_sum, mut dir_n, mut dir_sum_balanced) = (0.0, 0usize, 0.0);
        for (frame, dets) in run.detections.iter().enumerate() {
            let body = interpolate(&run.truth_body, frame as f64 * period_s);
            let st = body.radar_state(&world.robot);
            if body.omega_rps.abs() < 0.02 && body.v_mps > 0.1 {
                let (sy, cy) = st.pose.yaw_rad.sin_cos();
                let v = st.velocity_mps;
                let fwd = v[0] * cy + v[1] * sy;
                let right = v[0] * sy - v[1] * cy;
                let truth_dir = right.atan2(fwd);
                // Least squares of `doppler + right·sin(az) + fwd·cos(az) = 0` over the direct detections; balanced:
                // per 5° bin of |az| the left and right sides weigh the same (the Doppler's quantisation error
                // depends on |az| alone when driving straight, so it then cancels between the sides).
                let fit = |balanced: bool| -> Option<f64> {
                    let (mut a11, mut a12, mut a22, mut b1, mut b2, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0);
                    let bin = |az: f64| ((az.abs().to_degrees() / 5.0) as usize).min(17);
                    let mut counts = [[0.0f64; 2]; 18];
                    let direct = dets.iter().filter(|d| d.source == Source::Surface);
                    for d in direct.clone() {
                        counts[bin(d.azimuth_rad)][usize::from(d.azimuth_rad > 0.0)] += 1.0;
                    }
                    for d in direct {
                        let c = counts[bin(d.azimuth_rad)];
                        let w = if balanced {
                            c[0].min(c[1]) / c[usize::from(d.azimuth_rad > 0.0)].max(1.0)
                        } else {
                            1.0
                        };
                        let (ux, uy) = d.azimuth_rad.sin_cos();
                        let (ux, uy) = (ux * w.sqrt(), uy * w.sqrt());
                        let dd = d.doppler_mps * w.sqrt();
                        a11 += ux * ux;
                        a12 += ux * uy;
                        a22 += uy * uy;
                        b1 -= dd * ux;
                        b2 -= dd * uy;
                        n += 1;
                    }
                    let det = a11 * a22 - a12 * a12;
                    if n < 10 || det.abs() < 1e-9 {
                        return None;
                    }
                    let r = (a22 * b1 - a12 * b2) / det;
                    let f = (a11 * b2 - a12 * b1) / det;
                    Some(sim::world::wrap_angle(r.atan2(f) - truth_dir))
                };
                if let (Some(all), Some(balanced)) = (fit(false), fit(true)) {
                    dir_sum += all;
                    dir_sum_balanced += balanced;
                    dir_n += 1;
                }
            }
            let (s, c) = st.pose.yaw_rad.sin_cos();
            for d in dets {
                if d.source != Source::Surface {
                    continue;
                }
                let p = [
                    st.pose.x_m + d.y_m * c + d.x_m * s,
                    st.pose.y_m + d.y_m * s - d.x_m * c,
                ];
                if let Some((e, g, depth)) = offset_and_gain(&world.segments, p, [st.pose.x_m, st.pose.y_m]) {
                    depth_sum += depth;
                    depth_sq += depth * depth;
                    depth_n += 1;
                    seg_sum += e * g;
                    gg_sum += g * g;
                    let b = ((d.azimuth_rad.to_degrees() + 70.0) / 10.0).floor();
                    if (0.0..14.0).contains(&b) {
                        let bin = &mut bins[b as usize];
                        bin.0 += e * g;
                        bin.1 += g * g;
                        bin.2 += 1;
                    }
                }
                let q = world.start.inverse_apply(p);
                let cx = ((q[0] - minx) / res).floor();
                let cy = ((q[1] - miny) / res).floor();
                if cx >= 0.0 && cy >= 0.0 && (cx as u32) < w && (cy as u32) < h {
                    hits[(cy as u32 * w + cx as u32) as usize] += 1;
                }
            }
        }
        let map = ogm::OccupancyArray {
            width: w,
            height: h,
            resolution_m: res,
            origin_x_m: minx,
            origin_y_m: miny,
            data: hits
                .iter()
                .map(|&n| if n >= min_hits { 100 } else { 0 })
                .collect(),
        };
        let sc = sim::score::score_map(&map, &world, &run.truth, &opts)?;
        println!(
            "{name} m{k}: F1 {:.3} P {:.3} R {:.3}  azimuth bias {:+.2}° effective point rotation (clockwise) {:+.2}°",
            sc.f1,
            sc.precision,
            sc.recall,
            m.radar.azimuth_bias_deg,
            -(seg_sum / gg_sum.max(1e-12)).to_degrees()
        );
        let per_bin: Vec<String> = bins
            .iter()
            .map(|(eg, gg, n)| {
                if *n > 200 {
                    format!("{:+.2}", -(eg / gg).to_degrees())
                } else {
                    "  -  ".into()
                }
            })
            .collect();
        println!(
            "    Doppler fit direction error (clockwise), straight frames: all points {:+.2}°, balanced {:+.2}° ({dir_n} frames)",
            (dir_sum / dir_n.max(1) as f64).to_degrees(),
            (dir_sum_balanced / dir_n.max(1) as f64).to_degrees()
        );
        println!("    by azimuth -70..70 in 10°: {}", per_bin.join(" "));
        let dn = depth_n.max(1) as f64;
        let depth_mean = depth_sum / dn;
        println!(
            "    direct detections lie {:+.3} m behind their wall (σ {:.3} m, {depth_n} within 0.15 m)",
            depth_mean,
            (depth_sq / dn - depth_mean * depth_mean).max(0.0).sqrt()
        );
        sd += depth_mean.abs();
        sf += sc.f1;
        sp += sc.precision;
        sr += sc.recall;
    }
    let n = members.len().max(1) as f64;
    println!(
        "{name} mean: F1 {:.3} P {:.3} R {:.3} (min hits {min_hits}, {res} m cells); |depth| {:.3} m",
        sf / n,
        sp / n,
        sr / n,
        sd / n
    );
    Ok(())
}

/// The signed offset of `p` from the nearest wall (interior of the segment, within 0.15 m), how much a CCW
/// rotation of `p` about `o` moves it along that wall's normal per radian, and the offset's depth: positive
/// behind the wall as `o` sees it.
fn offset_and_gain(segs: &[sim::world::Segment], p: [f64; 2], o: [f64; 2]) -> Option<(f64, f64, f64)> {
    let w = sim::truth::offset_from_wall(segs, p, o, 0.15)?;
    let dp = [-(p[1] - o[1]), p[0] - o[0]];
    Some((w.offset_m, w.normal[0] * dp[0] + w.normal[1] * dp[1], w.depth_m))
}
