//! Faulty samples found and dropped before anything is fitted: ghost samples
//! (a marker that jumps away for a frame or a few), and labels that swap.
//!
//! # What is checked
//!
//! **The shape of each segment.** The markers of one segment keep their
//! distances, up to noise and skin artefact. For every pair of a segment's
//! markers, the trial's own median distance and its robust spread (1.4826 ×
//! the median absolute deviation) are taken over all frames; in a frame, a
//! pair is *off* when its distance is farther from the median than
//! [`SHAPE_SPREADS`] spreads and [`SHAPE_FLOOR_MM`] both. Then, frame by
//! frame:
//! - **A swap** within a segment: if exchanging two of its markers' samples
//!   leaves no pair off, the two are swapped there.
//! - **A marker off its segment:** the marker with the most pairs off is set
//!   aside, and again, until no pair among those left is off. A segment of
//!   two markers cannot say which of its two is wrong; the one whose path
//!   jumps more (below) is taken, or both when neither does.
//! - **A swap between segments:** two markers set aside in the same frames,
//!   each of which fits the other's segment, are reported as swapped.
//!
//! **The path of each marker.** A sample far from the midpoint of its two
//! neighbours, and farther from it than they are from each other, is a
//! spike (the edge of a step, where a swap begins, is not): farther than [`JUMP_SPREADS`] times the trial's
//! robust spread of that distance for the marker, and farther than
//! [`JUMP_FLOOR_MM`] and than half of what an acceleration of
//! [`MAX_ACCELERATION_M_S2`] moves a point in one frame at the trial's rate
//! (so that a fast tap is never taken for a spike). This is the only check
//! a marker alone on its segment gets (a distal phalanx's).
//!
//! Every sample found is dropped (made a gap), swapped ones too: the gap
//! filler or the fits then work around it. A warning names each marker, how
//! many samples were dropped, in which frames (the file's numbering), and
//! by how much it was off. Samples that are missing stay missing; nothing
//! else changes.
//!
//! The thresholds are the trial's own spreads, so a trial with more skin
//! motion tolerates more; the floors keep a clean trial, whose spreads are
//! a fraction of a millimetre, from losing good samples to noise. On the
//! virtual hand at the paper's settings (1 mm noise, 1 mm dorsum artefact,
//! coupled motion), no sample is dropped (test `a_clean_trial_loses_nothing`).

use handkin_io::MarkerData;
use nalgebra::Point3;

use crate::error::{Error, ErrorKind};
use crate::select::{frame_ranges, runs_of};

/// A pair is off its segment's shape beyond this many robust spreads...
pub const SHAPE_SPREADS: f64 = 8.0;

/// ...and beyond this distance, mm.
pub const SHAPE_FLOOR_MM: f64 = 5.0;

/// A sample is a spike beyond this many robust spreads of its distance from
/// its neighbours' midpoint...
pub const JUMP_SPREADS: f64 = 10.0;

/// ...and beyond this distance, mm...
pub const JUMP_FLOOR_MM: f64 = 10.0;

/// ...and beyond half of what this acceleration, m/s², moves a point in one
/// frame (a fingertip's in a fast tap stays well below it).
pub const MAX_ACCELERATION_M_S2: f64 = 100.0;

/// What [`drop_faults`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Faults {
    /// The trial with every faulty sample made a gap.
    pub data: MarkerData,
    /// `[marker][frame]`: true where a sample was dropped.
    pub dropped: Vec<Vec<bool>>,
    /// Pairs of markers found swapped, with the frames (indices from 0).
    pub swaps: Vec<Swap>,
}

/// Two markers whose labels swapped in some frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Swap {
    /// The two markers (indices into the trial's labels), the smaller first.
    pub markers: (usize, usize),
    /// The frames (indices from 0).
    pub frames: Vec<usize>,
}

impl Faults {
    /// How many samples were dropped.
    pub fn count(&self) -> usize {
        self.dropped.iter().flatten().filter(|&&d| d).count()
    }
}

fn present(p: &Option<Point3<f64>>) -> Option<Point3<f64>> {
    p.filter(|_| crate::usable_sample(p))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Median and robust spread (1.4826 × MAD) of the finite values.
fn robust(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    let m = median(&mut v);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    (m, 1.4826 * median(&mut dev))
}

/// One segment's pairs: their median distances and thresholds.
struct Shape {
    markers: Vec<usize>,
    /// `[a][b]` for a < b (indices into `markers`): median distance, threshold.
    pairs: Vec<Vec<(f64, f64)>>,
}

impl Shape {
    fn of(data: &MarkerData, markers: &[usize]) -> Self {
        let n = markers.len();
        let mut pairs = vec![vec![(f64::NAN, f64::INFINITY); n]; n];
        for a in 0..n {
            for b in a + 1..n {
                let (pa, pb) = (&data.points[markers[a]], &data.points[markers[b]]);
                let (m, s) = robust(
                    pa.iter()
                        .zip(pb)
                        .filter_map(|(x, y)| Some((present(x)? - present(y)?).norm())),
                );
                let t = (SHAPE_SPREADS * s).max(SHAPE_FLOOR_MM);
                pairs[a][b] = (m, t);
                pairs[b][a] = (m, t);
            }
        }
        Shape {
            markers: markers.to_vec(),
            pairs,
        }
    }

    /// How far pair (a, b) of the samples `p` (the segment's, in its order)
    /// is off, in excess of its threshold (mm; −∞ where one is missing).
    fn off(&self, a: usize, b: usize, p: &[Option<Point3<f64>>]) -> f64 {
        match (p[a], p[b]) {
            (Some(x), Some(y)) => self.excess(a, b, &x, &y),
            _ => f64::NEG_INFINITY,
        }
    }

    /// How many of marker `a`'s pairs are off among the samples `p`, and the
    /// largest distance off (mm from the pair's median).
    fn pairs_off(&self, a: usize, p: &[Option<Point3<f64>>]) -> (usize, f64) {
        let (mut count, mut worst) = (0usize, 0.0f64);
        for b in (0..self.markers.len()).filter(|&b| b != a) {
            let (x, y) = (a.min(b), a.max(b));
            let e = self.off(x, y, p);
            if e > 0.0 {
                count += 1;
                worst = worst.max(e + self.pairs[x][y].1);
            }
        }
        (count, worst)
    }

    /// How far pair (a, b) with these two samples is off, in excess of its
    /// threshold (mm; ≤ 0 when not off).
    fn excess(&self, a: usize, b: usize, pa: &Point3<f64>, pb: &Point3<f64>) -> f64 {
        let (m, t) = self.pairs[a][b];
        if !m.is_finite() {
            return 0.0;
        }
        ((pa - pb).norm() - m).abs() - t
    }
}

/// The distance of each sample from the midpoint of its neighbours, where
/// it is farther from it than the neighbours are from each other (a spike,
/// not the edge of a step, whose sample is half a step from the midpoint of
/// neighbours a whole step apart); 0 where it is not, NaN where a neighbour
/// is missing.
fn midpoint_offsets(path: &[Option<Point3<f64>>]) -> Vec<f64> {
    (0..path.len())
        .map(|k| {
            if k == 0 || k + 1 >= path.len() {
                return f64::NAN;
            }
            match (
                present(&path[k - 1]),
                present(&path[k]),
                present(&path[k + 1]),
            ) {
                (Some(a), Some(p), Some(b)) => {
                    let o = (p - Point3::from((a.coords + b.coords) / 2.0)).norm();
                    if o > (b - a).norm() { o } else { 0.0 }
                }
                _ => f64::NAN,
            }
        })
        .collect()
}

/// Finds ghost samples and swapped labels in `data` and drops them (see the
/// module docs). `segments` are the rigid groups of markers, as indices into
/// `data.labels` (a marker in no group gets only the path check).
///
/// # Errors
/// A group naming a marker the trial does not have, or a marker in two groups.
pub fn drop_faults(data: &MarkerData, segments: &[Vec<usize>]) -> Result<Faults, Error> {
    drop_faults_of(data, segments, false)
}

/// [`drop_faults`], checking only the markers in `segments` when
/// `grouped_only` (a calibration or a measurement, which use no other
/// marker: the others are left as they are, and no warning names them).
///
/// # Errors
/// As [`drop_faults`].
pub fn drop_faults_of(
    data: &MarkerData,
    segments: &[Vec<usize>],
    grouped_only: bool,
) -> Result<Faults, Error> {
    let owner = owners(data, segments)?;
    let mut scan = Scan::new(data);
    scan.check_paths();
    if grouped_only {
        for (m, o) in owner.iter().enumerate() {
            if o.is_none() {
                scan.dropped[m].iter_mut().for_each(|d| *d = false);
                scan.off_by[m] = 0.0;
            }
        }
    }
    let shapes: Vec<Shape> = segments
        .iter()
        .filter(|s| s.len() >= 2)
        .map(|s| Shape::of(data, s))
        .collect();
    for shape in &shapes {
        for k in 0..scan.frames {
            scan.check_shape(shape, k);
        }
    }
    scan.swaps_between_segments(&shapes, &owner);
    Ok(scan.finish())
}

/// The segment of each marker (an index into `segments`), checked.
fn owners(data: &MarkerData, segments: &[Vec<usize>]) -> Result<Vec<Option<usize>>, Error> {
    let n_markers = data.labels.len();
    let mut owner = vec![None; n_markers];
    for (g, seg) in segments.iter().enumerate() {
        for &m in seg {
            if m >= n_markers {
                return Err(Error::new(
                    ErrorKind::Request,
                    format!(
                        "{}: fault check: marker index {m} is past the trial's {n_markers} markers",
                        data.source
                    ),
                ));
            }
            if owner[m].is_some() {
                return Err(Error::new(
                    ErrorKind::Request,
                    format!(
                        "{}: fault check: marker {} is in two segments",
                        data.source,
                        data.labels[m].trim()
                    ),
                ));
            }
            owner[m] = Some(g);
        }
    }
    Ok(owner)
}

/// What the checks have found so far.
struct Scan<'a> {
    data: &'a MarkerData,
    frames: usize,
    /// `[marker][frame]`: dropped.
    dropped: Vec<Vec<bool>>,
    /// Each marker's largest distance off, mm, for its warning.
    off_by: Vec<f64>,
    /// `[marker][frame]`: how far the path check's distance exceeds its
    /// threshold (NaN where it was not measured), to tell a pair's two apart.
    jumps: Vec<Vec<f64>>,
    swaps: Vec<Swap>,
    /// The markers the shape check set aside, frame by frame.
    aside: Vec<Vec<usize>>,
}

impl<'a> Scan<'a> {
    fn new(data: &'a MarkerData) -> Self {
        let frames = data.points.iter().map(Vec::len).max().unwrap_or(0);
        let n = data.labels.len();
        Scan {
            data,
            frames,
            dropped: vec![vec![false; frames]; n],
            off_by: vec![0.0; n],
            jumps: Vec::with_capacity(n),
            swaps: Vec::new(),
            aside: vec![Vec::new(); frames],
        }
    }

    fn sample(&self, m: usize, k: usize) -> Option<Point3<f64>> {
        self.data.points[m].get(k).and_then(present)
    }

    fn add_swap(&mut self, a: usize, b: usize, k: usize) {
        let key = (a.min(b), a.max(b));
        match self.swaps.iter_mut().find(|s| s.markers == key) {
            Some(s) => s.frames.push(k),
            None => self.swaps.push(Swap {
                markers: key,
                frames: vec![k],
            }),
        }
    }

    /// The path check: spikes, each a local peak of its distance from its
    /// neighbours' midpoint beyond the marker's threshold.
    fn check_paths(&mut self) {
        let dt = 1.0 / self.data.rate_hz;
        let accel_floor = if dt.is_finite() && dt > 0.0 {
            0.5 * MAX_ACCELERATION_M_S2 * 1000.0 * dt * dt
        } else {
            f64::INFINITY
        };
        for (m, path) in self.data.points.iter().enumerate() {
            let off = midpoint_offsets(path);
            let (_, s) = robust(off.iter().copied());
            let t = (JUMP_SPREADS * s).max(JUMP_FLOOR_MM).max(accel_floor);
            let mut excess = vec![f64::NAN; path.len()];
            for (k, &o) in off.iter().enumerate() {
                if o.is_finite() {
                    excess[k] = o - t;
                }
                // A spike is a local peak: its neighbours are off by about half.
                let peak = o.is_finite()
                    && o > t
                    && (k == 0 || off[k - 1].is_nan() || off[k - 1] <= o)
                    && (k + 1 >= off.len() || off[k + 1].is_nan() || off[k + 1] <= o);
                if peak {
                    self.dropped[m][k] = true;
                    self.off_by[m] = self.off_by[m].max(o);
                }
            }
            self.jumps.push(excess);
        }
    }

    /// The shape check of one segment in frame `k`: a swap within it, else
    /// the markers set aside until no pair is off.
    fn check_shape(&mut self, shape: &Shape, k: usize) {
        let n = shape.markers.len();
        let p: Vec<Option<Point3<f64>>> = shape
            .markers
            .iter()
            .map(|&m| {
                if self.dropped[m][k] {
                    None
                } else {
                    self.sample(m, k)
                }
            })
            .collect();
        let all_fit = |q: &[Option<Point3<f64>>]| {
            (0..n).all(|a| (a + 1..n).all(|b| shape.off(a, b, q) <= 0.0))
        };
        if all_fit(&p) {
            return;
        }
        // A swap within the segment (three markers or more, so that the
        // exchange is seen against a third).
        if n >= 3 {
            for a in 0..n {
                for b in a + 1..n {
                    if p[a].is_none() || p[b].is_none() {
                        continue;
                    }
                    let mut q = p.clone();
                    q.swap(a, b);
                    if all_fit(&q) {
                        let (ma, mb) = (shape.markers[a], shape.markers[b]);
                        self.dropped[ma][k] = true;
                        self.dropped[mb][k] = true;
                        self.add_swap(ma, mb, k);
                        return;
                    }
                }
            }
        }
        self.set_aside(shape, k, p);
    }

    /// Sets aside the marker with the most pairs off, until none is.
    fn set_aside(&mut self, shape: &Shape, k: usize, mut left: Vec<Option<Point3<f64>>>) {
        let n = shape.markers.len();
        loop {
            let counts: Vec<(usize, f64)> = (0..n).map(|a| shape.pairs_off(a, &left)).collect();
            let most = counts.iter().map(|c| c.0).max().unwrap_or(0);
            if most == 0 {
                return;
            }
            let tied: Vec<usize> = (0..n).filter(|&a| counts[a].0 == most).collect();
            let chosen = if tied.len() == 1 {
                tied
            } else {
                self.choose(shape, k, &tied, &counts, most)
            };
            for a in chosen {
                let m = shape.markers[a];
                self.dropped[m][k] = true;
                self.off_by[m] = self.off_by[m].max(counts[a].1);
                self.aside[k].push(m);
                left[a] = None;
            }
        }
    }

    /// Among markers with as many pairs off: the one whose path jumps more,
    /// when one clearly does; else, where several disjoint pairs are off at
    /// once, the worst; else all of them (they cannot be told apart).
    fn choose(
        &self,
        shape: &Shape,
        k: usize,
        tied: &[usize],
        counts: &[(usize, f64)],
        most: usize,
    ) -> Vec<usize> {
        let jump = |a: usize| {
            self.jumps[shape.markers[a]]
                .get(k)
                .copied()
                .unwrap_or(f64::NAN)
        };
        let mut by_jump = tied.to_vec();
        by_jump.sort_by(|&x, &y| jump(y).total_cmp(&jump(x)));
        let (j0, j1) = (jump(by_jump[0]), jump(by_jump[1]));
        if j0.is_finite()
            && j0 > -JUMP_FLOOR_MM / 2.0
            && (j1.is_nan() || j1 <= j0 - JUMP_FLOOR_MM / 2.0)
        {
            vec![by_jump[0]]
        } else if most == 1 && tied.len() > 2 {
            let worst = *tied
                .iter()
                .max_by(|&&x, &&y| counts[x].1.total_cmp(&counts[y].1))
                .unwrap_or(&tied[0]);
            vec![worst]
        } else {
            tied.to_vec()
        }
    }

    /// Swaps between segments: two markers of different segments set aside
    /// in the same frame, each of which fits the other's segment there.
    fn swaps_between_segments(&mut self, shapes: &[Shape], owner: &[Option<usize>]) {
        let shape_of =
            |m: usize| owner[m].and_then(|_| shapes.iter().find(|s| s.markers.contains(&m)));
        let mut found = Vec::new();
        for (k, aside) in self.aside.iter().enumerate() {
            for (i, &a) in aside.iter().enumerate() {
                for &b in &aside[i + 1..] {
                    if owner[a] == owner[b] {
                        continue;
                    }
                    let (Some(pa), Some(pb)) = (self.sample(a, k), self.sample(b, k)) else {
                        continue;
                    };
                    // b's sample where a belongs, and a's where b belongs.
                    let fits = |m: usize, sample: &Point3<f64>| {
                        shape_of(m).is_some_and(|s| self.fits_in(s, m, sample, k))
                    };
                    if fits(a, &pb) && fits(b, &pa) {
                        found.push((a, b, k));
                    }
                }
            }
        }
        for (a, b, k) in found {
            self.add_swap(a, b, k);
        }
    }

    /// Whether `sample`, in marker `m`'s place, fits `m`'s segment in frame
    /// `k` against the segment's markers that are still there.
    fn fits_in(&self, shape: &Shape, m: usize, sample: &Point3<f64>, k: usize) -> bool {
        let Some(slot) = shape.markers.iter().position(|&x| x == m) else {
            return false;
        };
        let mut checked = 0;
        for (o, &other) in shape.markers.iter().enumerate() {
            if o == slot || self.dropped[other][k] {
                continue;
            }
            let Some(q) = self.sample(other, k) else {
                continue;
            };
            if shape.excess(slot, o, sample, &q) > 0.0 {
                return false;
            }
            checked += 1;
        }
        checked > 0
    }

    /// The trial with the dropped samples made gaps, and the warnings.
    fn finish(self) -> Faults {
        let data = self.data;
        let mut out = data.clone();
        let mut in_swap = vec![vec![false; self.frames]; data.labels.len()];
        for s in &self.swaps {
            let (a, b) = s.markers;
            for &k in &s.frames {
                in_swap[a][k] = true;
                in_swap[b][k] = true;
            }
            let rest = self.frames - s.frames.len();
            out.warnings.push(format!(
                "fault check: markers {} and {} have swapped places in {} ({} frame{}) against the other {rest} \
                 frames of their segment; their samples there were dropped",
                data.labels[a].trim(),
                data.labels[b].trim(),
                frame_ranges(data.first_frame, &runs_of(&s.frames), "run"),
                s.frames.len(),
                if s.frames.len() == 1 { "" } else { "s" }
            ));
        }
        for (m, dropped) in self.dropped.iter().enumerate() {
            let ks: Vec<usize> = (0..self.frames)
                .filter(|&k| dropped[k] && !in_swap[m][k])
                .collect();
            if !ks.is_empty() {
                out.warnings.push(format!(
                    "fault check: marker {}: {} sample{} dropped as faulty, in {} (off its segment's shape or its \
                     own path by up to {:.0} mm)",
                    data.labels[m].trim(),
                    ks.len(),
                    if ks.len() == 1 { "" } else { "s" },
                    frame_ranges(data.first_frame, &runs_of(&ks), "run"),
                    self.off_by[m]
                ));
            }
            for (k, d) in dropped.iter().enumerate() {
                if *d && let Some(slot) = out.points[m].get_mut(k) {
                    *slot = None;
                }
            }
        }
        Faults {
            data: out,
            dropped: self.dropped,
            swaps: self.swaps,
        }
    }
}
