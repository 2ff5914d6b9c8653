//! What is observed of a run (spec §5), each its own piece: head-centre velocities,
//! tail-end and head-centre distances between swimmers, the raw trajectory.

use super::geometry::{Layout, head_centre};
use std::fmt::Debug;
use std::io::Write;

/// The positions of all swimmers at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub layout: &'a Layout,
    pub x: &'a [f64],
    pub y: &'a [f64],
}

impl Frame<'_> {
    /// Number of swimmers in the frame.
    pub fn swimmers(&self) -> usize {
        self.x.len() / self.layout.len()
    }
    /// Head centre of swimmer `i` (0-based): mean of its head points.
    pub fn head_centre(&self, i: usize) -> [f64; 2] {
        let n = self.layout.len();
        head_centre(self.layout, &self.x[i * n..(i + 1) * n], &self.y[i * n..(i + 1) * n])
    }
    /// Free tail end `X_1` of swimmer `i` (0-based).
    pub fn tail_end(&self, i: usize) -> [f64; 2] {
        let j = i * self.layout.len() + self.layout.tail_end();
        [self.x[j], self.y[j]]
    }
}

/// One observed quantity: a few outputs per observation time, computed from the frames at
/// the previous and the current observation time.
pub trait Observable: Send + Sync + Debug {
    /// Channel names of the outputs of one observation, in output order.
    fn channels(&self) -> Vec<String>;
    /// Append the outputs of the observation at `t_k` (frames at `t_{k−1}` and `t_k`,
    /// `dt_obs = t_k − t_{k−1}`).
    fn observe(&self, prev: Frame<'_>, cur: Frame<'_>, dt_obs: f64, out: &mut Vec<f64>);
}

/// Head-centre velocity `(c(t_k) − c(t_{k−1})) / Δ_obs` of each listed swimmer: channels
/// `vx, vy` per swimmer.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadVelocity {
    /// 0-based swimmer indices.
    pub swimmers: Vec<usize>,
}

impl Observable for HeadVelocity {
    fn channels(&self) -> Vec<String> {
        self.swimmers.iter().flat_map(|_| ["vx".to_string(), "vy".to_string()]).collect()
    }
    fn observe(&self, prev: Frame<'_>, cur: Frame<'_>, dt_obs: f64, out: &mut Vec<f64>) {
        for &i in &self.swimmers {
            let (a, b) = (prev.head_centre(i), cur.head_centre(i));
            out.push((b[0] - a[0]) / dt_obs);
            out.push((b[1] - a[1]) / dt_obs);
        }
    }
}

/// Distances between the tail ends `|X_1^(i) − X_1^(j)|` and between the head centres
/// `|c^(i) − c^(j)|` of each listed pair: channels `tail, head` per pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Distances {
    /// 0-based swimmer index pairs.
    pub pairs: Vec<[usize; 2]>,
}

impl Observable for Distances {
    fn channels(&self) -> Vec<String> {
        self.pairs.iter().flat_map(|_| ["tail".to_string(), "head".to_string()]).collect()
    }
    fn observe(&self, _prev: Frame<'_>, cur: Frame<'_>, _dt_obs: f64, out: &mut Vec<f64>) {
        let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        for &[i, j] in &self.pairs {
            out.push(dist(cur.tail_end(i), cur.tail_end(j)));
            out.push(dist(cur.head_centre(i), cur.head_centre(j)));
        }
    }
}

/// The raw trajectory: every point of every swimmer at a sequence of times.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub layout: Layout,
    pub swimmers: usize,
    /// Frame times, increasing (the first is the initial time).
    pub times: Vec<f64>,
    /// x of frame f, point p (all swimmers back to back) at `f · points + p`.
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl Trajectory {
    /// An empty trajectory with room for `frames` frames.
    pub fn with_capacity(layout: Layout, swimmers: usize, frames: usize) -> Self {
        let n = layout.len() * swimmers * frames;
        Trajectory {
            layout,
            swimmers,
            times: Vec::with_capacity(frames),
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
        }
    }
    /// Points per frame.
    pub fn points(&self) -> usize {
        self.layout.len() * self.swimmers
    }
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.times.len()
    }
    /// True when no frame was recorded.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
    /// Append a frame.
    pub fn push(&mut self, t: f64, x: &[f64], y: &[f64]) {
        self.times.push(t);
        self.x.extend_from_slice(x);
        self.y.extend_from_slice(y);
    }
    /// Frame `f`.
    pub fn frame(&self, f: usize) -> Frame<'_> {
        let n = self.points();
        Frame { layout: &self.layout, x: &self.x[f * n..(f + 1) * n], y: &self.y[f * n..(f + 1) * n] }
    }
    /// Write `time,swimmer,point,x,y` rows (swimmer 1-based, point 0-based in swimmer
    /// order: flagellum `X_1 …` then head `Y_0 …`).
    pub fn write_csv(&self, mut w: impl Write) -> std::io::Result<()> {
        writeln!(w, "time,swimmer,point,x,y")?;
        let n = self.layout.len();
        for f in 0..self.len() {
            let fr = self.frame(f);
            for i in 0..self.swimmers {
                for p in 0..n {
                    let j = i * n + p;
                    writeln!(w, "{},{},{},{:.12e},{:.12e}", self.times[f], i + 1, p, fr.x[j], fr.y[j])?;
                }
            }
        }
        Ok(())
    }
}
