//! Synthetic robot walks over the bundled CC0 photos, to evaluate novelty detection (SPEC
//! §5.1): each photo is a context; a camera of 96x72 pixels pans and zooms slowly over it
//! (views of 1x to 1.7x the frame size, reduced with an area filter, as a lens would).
//!
//! One walk (one seed): `taught` contexts are taught with `teach` frames each (48 by
//! default), taken evenly along a long walk of 192 frames over the photo; then a tour
//! visits all eight contexts in a random order, 30 consecutive frames each, from another walk
//! (another start, so a taught context is seen again from places the teaching passed by).
//! Each class founded gets the next `extra` frames as views (the thesis trained 5).
//! The tour is clustered with `border = "novelty"` from the taught model; the report gives the
//! new classes founded, the purity of the classes over the tour's frames, the detection delay
//! (frames from entering an unseen context to the frame that founded its class), false
//! foundings (classes founded while in a taught context) and, for three false-alarm settings,
//! how `classify --reject` treats the tour's frames (accepted of taught contexts, rejected of
//! unseen ones).

use crate::classify::{record, Clusterer, Decided, Model, Status};
use crate::config::{ClusterBorder, Config};
use crate::cpu::CpuExtractor;
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::image::decode_gray;
use crate::plane::Plane;
use serde::Serialize;

/// The eight contexts (the photos in `data/`, see its README for their licences).
pub const CONTEXTS: [(&str, &[u8]); 8] = [
    ("brick", include_bytes!("../../data/brick.png")),
    ("grass", include_bytes!("../../data/grass.png")),
    ("gravel", include_bytes!("../../data/gravel.png")),
    ("camera", include_bytes!("../../data/camera.png")),
    ("coffee", include_bytes!("../../data/coffee.png")),
    ("chelsea", include_bytes!("../../data/chelsea.png")),
    ("astronaut", include_bytes!("../../data/astronaut.png")),
    ("rocket", include_bytes!("../../data/rocket.png")),
];

/// Frame size of the walks' camera.
pub const FRAME: (usize, usize) = (96, 72);
/// Frames of the walk a taught context's teaching frames are taken from.
pub const TEACH_WALK: usize = 192;
const VISIT: usize = 30;
/// The false-alarm settings of the ROC points.
pub const ROC_RATES: [f64; 3] = [0.001, 0.01, 0.05];
/// The false-alarm rate whose threshold [`Report::separation`] scales.
const SEPARATION_RATE: f64 = 0.01;
/// The share of taught contexts' tour frames [`Report::separation`]'s threshold accepts.
pub const SEPARATION_ACCEPT: f64 = 0.95;

/// splitmix64: a small seeded generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The weights of an area filter along one axis: output cell i covers [x0 + i·s, x0 + (i+1)·s)
/// of the input (s ≥ 1), each input pixel weighted by its overlap.
fn area_weights(x0: f64, s: f64, n: usize) -> Vec<Vec<(usize, f64)>> {
    (0..n)
        .map(|i| {
            let (a, b) = (x0 + i as f64 * s, x0 + (i + 1) as f64 * s);
            let mut w = Vec::new();
            let mut j = a.floor() as usize;
            while (j as f64) < b {
                let overlap = (b.min(j as f64 + 1.0) - a.max(j as f64)).max(0.0);
                if overlap > 0.0 {
                    w.push((j, overlap / s));
                }
                j += 1;
            }
            w
        })
        .collect()
}

/// The view of `img` from (x0, y0) of `zoom` times the frame size, reduced to the frame size
/// with an area filter.
pub fn view(img: &Plane, x0: f64, y0: f64, zoom: f64) -> Plane {
    let (w, h) = FRAME;
    let (wx, wy) = (area_weights(x0, zoom, w), area_weights(y0, zoom, h));
    let mut out = Plane::zeros(w, h);
    let mut row = vec![0.0; w];
    for (y, ry) in wy.iter().enumerate() {
        row.iter_mut().for_each(|v| *v = 0.0);
        for &(j, a) in ry {
            let src = img.row(j.min(img.height - 1));
            for (x, rx) in wx.iter().enumerate() {
                let s: f64 = rx.iter().map(|&(k, b)| b * src[k.min(img.width - 1)]).sum();
                row[x] += a * s;
            }
        }
        out.row_mut(y).copy_from_slice(&row);
    }
    out
}

/// A camera's path over a photo: where it looks, how much of it it sees, where it is heading.
struct CameraPath {
    x: f64,
    y: f64,
    zoom: f64,
    dir: f64,
    dz: f64,
    zmin: f64,
    zmax: f64,
}

impl CameraPath {
    /// A random start: the camera sees `views` (MIN, MAX) of the photo's width.
    fn start(img: &Plane, views: (f64, f64), rng: &mut Rng) -> CameraPath {
        let (fw, fh) = (FRAME.0 as f64, FRAME.1 as f64);
        // The largest view of the frame's aspect that fits, in frame widths.
        let full = (img.width as f64 / fw).min(img.height as f64 / fh);
        let (zmin, zmax) = (views.0 * full, views.1 * full);
        let zoom = zmin + (zmax - zmin) * rng.uniform();
        let x = rng.uniform() * (img.width as f64 - fw * zoom);
        let y = rng.uniform() * (img.height as f64 - fh * zoom);
        let dir = rng.uniform() * std::f64::consts::TAU;
        CameraPath {
            x,
            y,
            zoom,
            dir,
            dz: 0.004 * full,
            zmin,
            zmax,
        }
    }

    /// One step: turn by `turn`, move `speed` pixels, zoom in or out slowly (bouncing between
    /// the view limits), bouncing off the photo's edges.
    fn step(&mut self, img: &Plane, turn: f64, speed: f64) {
        let (fw, fh) = (FRAME.0 as f64, FRAME.1 as f64);
        self.dir += turn;
        self.x += speed * self.dir.cos();
        self.y += speed * self.dir.sin();
        self.zoom += self.dz;
        if self.zoom > self.zmax || self.zoom < self.zmin {
            self.dz = -self.dz;
            self.zoom = self.zoom.clamp(self.zmin, self.zmax);
        }
        let (xmax, ymax) = (
            img.width as f64 - fw * self.zoom,
            img.height as f64 - fh * self.zoom,
        );
        if self.x < 0.0 || self.x > xmax {
            self.dir = std::f64::consts::PI - self.dir;
            self.x = self.x.clamp(0.0, xmax);
        }
        if self.y < 0.0 || self.y > ymax {
            self.dir = -self.dir;
            self.y = self.y.clamp(0.0, ymax);
        }
    }
}

/// `n` frames of a slow walk over `img`: the camera sees `views` (MIN, MAX) of the photo's
/// width (by default 45% to 75%: a room seen from inside it), drifting a few pixels a frame in
/// a slowly turning direction (bouncing off the photo's edges) and zooming in and out slowly.
fn walk(img: &Plane, n: usize, views: (f64, f64), rng: &mut Rng) -> Vec<Plane> {
    let mut p = CameraPath::start(img, views, rng);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push(view(img, p.x, p.y, p.zoom));
        let turn = (rng.uniform() - 0.5) * 0.6;
        let speed = 1.0 + 2.0 * rng.uniform();
        p.step(img, turn, speed);
    }
    out
}

/// `n` frames of a hard walk over `img` (`vctx walks --hard`): the walk of [`walk`], seen
/// through a camera whose perspective drifts (a homography: the view tilts up to ±25% in
/// depth and turns up to ±12°, slowly), whose exposure wanders (gain 0.55 to 1.5, gamma 0.7 to
/// 1.4) and sometimes jumps (1 frame in 40), with motion blur on 1 frame in 5 (a 2 to 7
/// pixel streak in the direction of travel) and sensor noise (σ 0.01, more when dark).
fn hard_walk(img: &Plane, n: usize, views: (f64, f64), rng: &mut Rng) -> Vec<Plane> {
    let mut p = CameraPath::start(img, views, rng);
    let (mut tilt_x, mut tilt_y, mut turn) = (0.0f64, 0.0f64, 0.0f64);
    let (mut gain, mut gamma) = (1.0f64, 1.0f64);
    let mut normal = || {
        let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut frames = Vec::with_capacity(n);
    let mut states = Vec::with_capacity(n);
    // The path first (as `walk` moves), then each frame rendered.
    for _ in 0..n {
        states.push((p.x, p.y, p.zoom, tilt_x, tilt_y, turn, gain, gamma, p.dir));
        let heading = 0.3 * normal().clamp(-2.0, 2.0);
        let speed = 1.0 + normal().abs();
        p.step(img, heading, speed);
        tilt_x = (tilt_x + 0.01 * normal()).clamp(-0.25, 0.25);
        tilt_y = (tilt_y + 0.01 * normal()).clamp(-0.25, 0.25);
        turn = (turn + 0.005 * normal()).clamp(-0.21, 0.21);
        gain = (gain * (1.0 + 0.02 * normal())).clamp(0.55, 1.5);
        gamma = (gamma * (1.0 + 0.01 * normal())).clamp(0.7, 1.4);
        if normal().abs() > 2.24 {
            // An exposure jump (about 1 frame in 40).
            gain = 0.55 + 0.95 * ((normal() * 0.3 + 0.5).clamp(0.0, 1.0));
        }
    }
    for (x, y, zoom, tx, ty, turn, gain, gamma, dir) in states {
        let mut f = projected(img, (x, y, zoom), (tx, ty, turn));
        if normal().abs() > 1.28 {
            // Motion blur on about 1 frame in 5.
            let len = 2 + (normal().abs() * 2.5).min(5.0) as usize;
            f = streak(&f, len, dir);
        }
        let sigma = 0.01 / gain.min(1.0);
        for v in f.data.iter_mut() {
            let exposed = (gain * *v).clamp(0.0, 1.0).powf(gamma);
            *v = (exposed + sigma * normal()).clamp(0.0, 1.0);
        }
        frames.push(f);
    }
    frames
}

/// The frame of a camera at (x, y) seeing `zoom` frame sizes of `img`, tilted by (tx, ty)
/// (the far edge of the view nearer by that fraction: a homography) and turned by `turn`
/// radians about the view's centre; each pixel the mean of 3x3 bilinear samples (the lens's
/// area filter, roughly).
fn projected(img: &Plane, (x, y, zoom): (f64, f64, f64), (tx, ty, turn): (f64, f64, f64)) -> Plane {
    let (w, h) = FRAME;
    let (cx, cy) = (x + zoom * w as f64 / 2.0, y + zoom * h as f64 / 2.0);
    let (c, s) = (turn.cos(), turn.sin());
    let sample = |px: f64, py: f64| -> f64 {
        let (px, py) = (
            px.clamp(0.0, (img.width - 1) as f64),
            py.clamp(0.0, (img.height - 1) as f64),
        );
        let (x0, y0) = (px.floor() as usize, py.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
        let (fx, fy) = (px - x0 as f64, py - y0 as f64);
        let at = |xx: usize, yy: usize| img.data[yy * img.width + xx];
        (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x1, y0))
            + fy * ((1.0 - fx) * at(x0, y1) + fx * at(x1, y1))
    };
    let mut out = Plane::zeros(w, h);
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (di, dj) in [-1.0, 0.0, 1.0]
                .iter()
                .flat_map(|a| [-1.0, 0.0, 1.0].map(|b| (*a, b)))
            {
                // Frame coordinates in [-1, 1], then the projective divide.
                let u = 2.0 * (i as f64 + 0.5 + di / 3.0) / w as f64 - 1.0;
                let v = 2.0 * (j as f64 + 0.5 + dj / 3.0) / h as f64 - 1.0;
                let q = 1.0 + tx * u + ty * v;
                let (u, v) = (u / q, v / q);
                let (ru, rv) = (c * u - s * v, s * u + c * v);
                acc += sample(
                    cx + ru * zoom * w as f64 / 2.0,
                    cy + rv * zoom * h as f64 / 2.0,
                );
            }
            out.data[j * w + i] = acc / 9.0;
        }
    }
    out
}

/// A motion-blur streak: each pixel the mean of `len` pixels along `dir`.
fn streak(f: &Plane, len: usize, dir: f64) -> Plane {
    let (dx, dy) = (dir.cos(), dir.sin());
    let mut out = Plane::zeros(f.width, f.height);
    for y in 0..f.height {
        for x in 0..f.width {
            let mut acc = 0.0;
            for k in 0..len {
                let t = k as f64 - (len - 1) as f64 / 2.0;
                let sx = (x as f64 + t * dx).round().clamp(0.0, (f.width - 1) as f64) as usize;
                let sy = (y as f64 + t * dy)
                    .round()
                    .clamp(0.0, (f.height - 1) as f64) as usize;
                acc += f.data[sy * f.width + sx];
            }
            out.data[y * f.width + x] = acc / len as f64;
        }
    }
    out
}

/// One walk's figures.
#[derive(Clone, Debug, Serialize)]
pub struct WalkReport {
    /// The walk's seed.
    pub seed: u64,
    /// The contexts taught and unseen.
    pub taught: Vec<String>,
    /// See [`WalkReport::taught`].
    pub unseen: Vec<String>,
    /// Classes founded during the tour.
    pub founded: usize,
    /// Classes founded while the tour was in a taught context.
    pub false_foundings: usize,
    /// Unseen contexts whose visit founded a class.
    pub detected: usize,
    /// Per detected unseen context: frames from entering it to the frame that founded its class.
    pub delays: Vec<usize>,
    /// Purity of the classes over the tour's frames assigned to them.
    pub purity: f64,
    /// Per false-alarm rate of [`ROC_RATES`] and the configured one: (rate, accepted of taught
    /// contexts' frames, rejected of unseen contexts' frames) by the taught model.
    pub roc: Vec<(f64, f64, f64)>,
    /// Per tour frame: (of a taught context, its statistic over the threshold of
    /// false_alarm 0.01), for [`Report::separation`].
    #[serde(skip)]
    pub ratios: Vec<(bool, f64)>,
}

/// The figures over all walks.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Each walk.
    pub walks: Vec<WalkReport>,
    /// Persistence and false-alarm rate of the clustering.
    pub persist: u32,
    /// See [`Report::persist`].
    pub false_alarm: f64,
    /// How the walks were made.
    #[serde(flatten)]
    pub settings: Settings,
    /// See [`Report::separation`].
    pub separation: Option<(f64, f64)>,
}

fn photos() -> Result<Vec<(String, Plane)>> {
    CONTEXTS
        .iter()
        .map(|(n, b)| {
            let p = decode_gray(b).map_err(|e| e.for_source(&format!("<embedded {n}.png>")))?;
            Ok((n.to_string(), p))
        })
        .collect()
}

/// How the walks are made (`vctx walks`' options).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Settings {
    /// Contexts taught (the rest are unseen), of the eight.
    pub taught: usize,
    /// Frames taught per taught context, 2 to [`TEACH_WALK`].
    pub teach: usize,
    /// Frames trained into each class founded.
    pub extra: usize,
    /// The fraction of a photo's width the camera sees (min, max).
    pub views: (f64, f64),
    /// Hard walks: taught on the first `teach` frames of a walk, toured over
    /// its end, with a perspective that drifts, exposure that changes, motion blur and noise.
    pub hard: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            taught: 4,
            teach: 48,
            extra: 5,
            views: (0.45, 0.75),
            hard: false,
        }
    }
}

impl Settings {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        if !(1..=CONTEXTS.len()).contains(&self.taught) {
            return Err(Error::invalid(
                "walks taught",
                self.taught,
                format!("1 to {} contexts", CONTEXTS.len()),
            ));
        }
        if !(2..=TEACH_WALK).contains(&self.teach) {
            return Err(Error::invalid(
                "walks teach",
                self.teach,
                format!("2 to {TEACH_WALK} frames per taught context"),
            ));
        }
        if self.hard && self.teach > TEACH_WALK - VISIT {
            return Err(Error::invalid(
                "walks teach",
                self.teach,
                format!(
                    "2 to {} frames with hard walks (the walk's last {VISIT} are toured)",
                    TEACH_WALK - VISIT
                ),
            ));
        }
        let (lo, hi) = self.views;
        if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
            return Err(Error::invalid(
                "walks views",
                format!("{lo}-{hi}"),
                "MIN-MAX with 0 < MIN <= MAX <= 1",
            ));
        }
        Ok(())
    }
}

/// Runs walk `seed` under `cfg` and `set`.
pub fn one(
    cfg: &Config,
    photos: &[(String, Plane)],
    seed: u64,
    set: &Settings,
) -> Result<WalkReport> {
    let Settings {
        taught,
        teach,
        extra,
        views,
        hard,
    } = *set;
    let mut rng = Rng(seed.wrapping_mul(0xA076_1D64_78BD_642F));
    let mut order: Vec<usize> = (0..photos.len()).collect();
    // Fisher–Yates: which contexts are taught, then the tour's order.
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next() % (i as u64 + 1)) as usize);
    }
    let taught_set: Vec<usize> = order[..taught.min(order.len())].to_vec();
    let mut tour = order.clone();
    for i in (1..tour.len()).rev() {
        tour.swap(i, (rng.next() % (i as u64 + 1)) as usize);
    }
    let mut ex = CpuExtractor::with_threads(&cfg.features, 1)?;
    let mut model = Model::new(cfg.clone());
    // Teaching trains as `vctx train` does: with `[classifier] scale_shifts`, each frame's
    // band-shifted vectors too (SPEC §9.1).
    let shifts = cfg.classifier.scale_shifts as usize;
    // Hard walks: the tour sees a taught context at the end of the walk it was taught on.
    let mut later: Vec<Option<Vec<Plane>>> = vec![None; photos.len()];
    for &c in &taught_set {
        let taught_frames: Vec<Plane> = match hard {
            false => {
                let frames = walk(&photos[c].1, TEACH_WALK, views, &mut rng);
                (0..teach)
                    .map(|i| frames[i * TEACH_WALK / teach].clone())
                    .collect()
            }
            true => {
                let mut frames = hard_walk(&photos[c].1, TEACH_WALK, views, &mut rng);
                later[c] = Some(frames.split_off(TEACH_WALK - VISIT));
                frames.truncate(teach);
                frames
            }
        };
        for f in &taught_frames {
            for v in ex.extract_shifts(&Frame::from(f), shifts)? {
                model.train(&photos[c].0, &v, "teach")?;
            }
        }
    }
    // The tour: (true context, features).
    let mut stream = Vec::new();
    for &c in &tour {
        let frames = match (hard, later[c].take()) {
            (true, Some(f)) => f,
            (true, None) => hard_walk(&photos[c].1, VISIT, views, &mut rng),
            (false, _) => walk(&photos[c].1, VISIT, views, &mut rng),
        };
        for f in frames {
            stream.push((c, ex.extract(&Frame::from(&f))?));
        }
    }
    // classify --reject's ROC points, with the taught model.
    let mut roc = Vec::new();
    let mut ratios = Vec::new();
    // The three settings, and the configured one.
    let mut rates = ROC_RATES.to_vec();
    if !rates.contains(&cfg.novelty.false_alarm) {
        rates.push(cfg.novelty.false_alarm);
    }
    for &fa in &rates {
        let nov = crate::config::NoveltyConfig {
            false_alarm: fa,
            ..cfg.novelty.clone()
        };
        let (mut acc, mut kn, mut rej, mut un) = (0, 0, 0, 0);
        for (c, x) in &stream {
            let v = model.novelty(x, Some(&nov), "tour")?;
            if fa == SEPARATION_RATE {
                ratios.push((taught_set.contains(c), v.statistic / v.threshold));
            }
            if taught_set.contains(c) {
                kn += 1;
                acc += (!v.novel) as usize;
            } else {
                un += 1;
                rej += v.novel as usize;
            }
        }
        roc.push((
            fa,
            acc as f64 / kn.max(1) as f64,
            rej as f64 / un.max(1) as f64,
        ));
    }
    // Clustering the tour.
    let mut cluster = cfg.cluster.clone();
    cluster.border = ClusterBorder::Novelty;
    let mut clusterer = Clusterer::new(cluster, cfg.novelty.clone(), extra)?;
    let taught_classes = model.class_names().len();
    let mut decided: Vec<Option<Decided<usize>>> = vec![None; stream.len()];
    let mut founding = Vec::new();
    for (i, (_, x)) in stream.iter().enumerate() {
        for d in clusterer.push(&mut model, i, x.clone(), "tour")? {
            if let Some(m) = &d.merged {
                founding.retain(|f: &(usize, usize, usize)| f.0 != m.class);
            }
            if d.new {
                // Founded at frame i (the run's last), its first frame d.id.
                founding.push((d.class.unwrap_or(0), i, d.id));
            }
            record(&mut decided, d);
        }
    }
    for d in clusterer.finish() {
        let id = d.id;
        decided[id] = Some(d);
    }
    let classes = model.class_names().len();
    // Purity over the tour's frames assigned to a class (known or founded).
    let mut counts = vec![vec![0usize; photos.len()]; classes];
    for ((c, _), d) in stream.iter().zip(&decided) {
        if let Some(d) = d {
            if matches!(
                d.status,
                Status::Known | Status::Held | Status::Founded | Status::Extra | Status::Merged
            ) {
                if let Some(k) = d.class {
                    counts[k][*c] += 1;
                }
            }
        }
    }
    let assigned: usize = counts.iter().flatten().sum();
    let majority: usize = counts
        .iter()
        .map(|r| r.iter().copied().max().unwrap_or(0))
        .sum();
    let visit_of = |i: usize| i / VISIT;
    let mut delays = Vec::new();
    let mut detected_visits = std::collections::BTreeSet::new();
    let mut false_foundings = 0;
    for &(_, at, first) in &founding {
        let visit = visit_of(first);
        let context = tour[visit];
        if taught_set.contains(&context) {
            false_foundings += 1;
        } else if detected_visits.insert(visit) {
            delays.push(at - visit * VISIT + 1);
        }
    }
    Ok(WalkReport {
        seed,
        taught: taught_set.iter().map(|&c| photos[c].0.clone()).collect(),
        unseen: order[taught.min(order.len())..]
            .iter()
            .map(|&c| photos[c].0.clone())
            .collect(),
        founded: classes - taught_classes,
        false_foundings,
        detected: detected_visits.len(),
        delays,
        purity: majority as f64 / assigned.max(1) as f64,
        roc,
        ratios,
    })
}

/// Runs walks 1..=`seeds` under `cfg` and `set`.
pub fn evaluate(cfg: &Config, seeds: u64, set: &Settings) -> Result<Report> {
    set.validate()?;
    if seeds == 0 {
        // No walk has a purity or a delay: an empty report would print "lowest purity inf".
        return Err(crate::error::Error::invalid(
            "seeds",
            0,
            "at least 1 walk (seeds 1..=N)",
        ));
    }
    let photos = photos()?;
    let walks = (1..=seeds)
        .map(|s| one(cfg, &photos, s, set))
        .collect::<Result<Vec<_>>>()?;
    let separation = separation(&walks);
    Ok(Report {
        walks,
        persist: cfg.novelty.persist,
        false_alarm: cfg.novelty.false_alarm,
        settings: set.clone(),
        separation,
    })
}

/// How far the features separate the contexts, whatever the calibration: the threshold that
/// accepts SEPARATION_ACCEPT of the taught contexts' tour frames (as a multiple of the
/// false_alarm 0.01 threshold) and the share of unseen contexts' frames it rejects. None
/// without frames of both kinds.
fn separation(walks: &[WalkReport]) -> Option<(f64, f64)> {
    let mut known: Vec<f64> = Vec::new();
    let mut unseen: Vec<f64> = Vec::new();
    for &(k, r) in walks.iter().flat_map(|w| &w.ratios) {
        if k {
            known.push(r)
        } else {
            unseen.push(r)
        }
    }
    if known.is_empty() || unseen.is_empty() {
        return None;
    }
    known.sort_by(f64::total_cmp);
    // Nearest rank: the smallest threshold accepting at least the share.
    let i = ((SEPARATION_ACCEPT * known.len() as f64).ceil() as usize).clamp(1, known.len()) - 1;
    let t = known[i];
    let rejected = unseen.iter().filter(|&&r| r > t).count() as f64 / unseen.len() as f64;
    Some((t, rejected))
}

impl WalkReport {
    /// The walk founded one class in each unseen context's visit and none in taught ones.
    pub fn one_each(&self) -> bool {
        self.founded == self.unseen.len()
            && self.detected == self.unseen.len()
            && self.false_foundings == 0
    }
}

impl Report {
    /// Median of the detection delays over all walks.
    pub fn median_delay(&self) -> Option<usize> {
        let mut d: Vec<usize> = self.walks.iter().flat_map(|w| w.delays.clone()).collect();
        d.sort_unstable();
        d.get(d.len() / 2).copied()
    }

    /// A plain-text table: one line per walk, then the summary and the ROC points.
    pub fn table(&self) -> String {
        let set = &self.settings;
        let mut s = format!(
            "novelty walks{}: border novelty, persist {}, false_alarm {}, taught {} x {} frames, extra {}, views {}-{}\n{:>5} {:>7} {:>8} {:>9} {:>8} {:>7}  delays\n",
            if set.hard { " (hard: perspective, exposure, blur, noise; taught on each walk's start)" } else { "" },
            self.persist, self.false_alarm, set.taught, set.teach, set.extra, set.views.0, set.views.1, "seed", "unseen", "founded", "detected", "false", "purity"
        );
        for w in &self.walks {
            s.push_str(&format!(
                "{:>5} {:>7} {:>8} {:>9} {:>8} {:>7.3}  {:?}\n",
                w.seed,
                w.unseen.len(),
                w.founded,
                w.detected,
                w.false_foundings,
                w.purity,
                w.delays
            ));
        }
        let exact = self
            .walks
            .iter()
            .filter(|w| w.founded == w.unseen.len())
            .count();
        let one_each = self.walks.iter().filter(|w| w.one_each()).count();
        let purity = self
            .walks
            .iter()
            .map(|w| w.purity)
            .fold(f64::INFINITY, f64::min);
        s.push_str(&format!(
            "exactly k new classes in {exact} of {} walks (one in each unseen context and none in taught ones in {one_each}); lowest purity {purity:.3}; median delay {}\n",
            self.walks.len(),
            self.median_delay().map_or("-".into(), |d| d.to_string())
        ));
        s.push_str("classify --reject on the tours (taught model):\n");
        let rates: Vec<f64> = self
            .walks
            .first()
            .map_or(Vec::new(), |w| w.roc.iter().map(|r| r.0).collect());
        for (i, fa) in rates.iter().enumerate() {
            let n = self.walks.len().max(1) as f64;
            let acc: f64 = self.walks.iter().map(|w| w.roc[i].1).sum::<f64>() / n;
            let rej: f64 = self.walks.iter().map(|w| w.roc[i].2).sum::<f64>() / n;
            s.push_str(&format!(
                "  false_alarm {fa}: taught frames accepted {:.1}%, unseen frames rejected {:.1}%\n",
                100.0 * acc,
                100.0 * rej
            ));
        }
        if let Some((t, rej)) = self.separation {
            s.push_str(&format!(
                "separation: the threshold accepting {:.0}% of taught frames ({t:.2}x false_alarm {SEPARATION_RATE}'s) rejects {:.1}% of unseen frames\n",
                100.0 * SEPARATION_ACCEPT,
                100.0 * rej
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk_with(ratios: Vec<(bool, f64)>) -> WalkReport {
        WalkReport {
            seed: 1,
            taught: Vec::new(),
            unseen: Vec::new(),
            founded: 0,
            false_foundings: 0,
            detected: 0,
            delays: Vec::new(),
            purity: 1.0,
            roc: Vec::new(),
            ratios,
        }
    }

    #[test]
    fn separation_takes_the_threshold_accepting_95_percent_of_taught_frames() {
        // 40 taught frames at 0.05, 0.10, ..., 2.00 over two walks: the 38th smallest (1.90)
        // accepts 95%; unseen frames at 1.0, 1.9, 1.95, 3.0 and 4.0: three above it.
        let known: Vec<(bool, f64)> = (1..=40).map(|i| (true, i as f64 * 0.05)).collect();
        let unseen = [1.0, 1.9, 1.95, 3.0, 4.0].map(|r| (false, r));
        let walks = [
            walk_with(known[..20].iter().chain(&unseen[..2]).copied().collect()),
            walk_with(known[20..].iter().chain(&unseen[2..]).copied().collect()),
        ];
        let (t, rejected) = separation(&walks).unwrap();
        assert!((t - 1.9).abs() < 1e-12, "{t}");
        assert_eq!(rejected, 3.0 / 5.0);
        // Without unseen frames there is nothing to separate.
        assert!(separation(&[walk_with(known)]).is_none());
    }

    #[test]
    fn walks_stay_inside_the_photo_and_within_the_views() {
        // A photo whose value is its column over its width: a view's values span the share of
        // the width it sees.
        let (w, h) = (400, 300);
        let data = (0..w * h).map(|i| (i % w) as f64 / w as f64).collect();
        let img = Plane::from_vec(w, h, data).unwrap();
        let mut rng = Rng(7);
        for views in [(0.45, 0.75), (0.8, 1.0), (1.0, 1.0)] {
            let frames = walk(&img, 60, views, &mut rng);
            assert_eq!(frames.len(), 60);
            for f in &frames {
                assert_eq!((f.width, f.height), FRAME);
                let lo = f.data.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = f.data.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                assert!(lo >= 0.0 && hi < 1.0, "{views:?}: {lo} {hi}");
                // The first and last columns' centres are one view pixel inside its edges.
                let seen = (hi - lo) * FRAME.0 as f64 / (FRAME.0 - 1) as f64;
                assert!(
                    seen > views.0 - 0.01 && seen < views.1 + 0.01,
                    "{views:?}: sees {seen}"
                );
            }
        }
    }

    #[test]
    fn continuity_finds_one_class_per_unseen_context_where_runs_alone_do_not() {
        // docs/NOVELTY.md's 3x3 configuration, views of 80-100%, six walks.
        let mut cfg = Config::thesis();
        cfg.features.intensity = crate::config::Intensity::Rms;
        cfg.classifier.power = 0.5;
        cfg.novelty.false_alarm = 1e-4;
        // The rules under the Gaussian calibration, whose threshold the statistics fix, and
        // docs/novelty.toml's stream rules (every known and held frame trained, holds
        // uncapped, merge on).
        cfg.novelty.calibrate = crate::config::Calibrate::Gaussian;
        cfg.novelty.train_within = 2.0;
        cfg.novelty.hold_frames = 1_000_000;
        cfg.novelty.merge = true;
        let set = Settings {
            views: (0.8, 1.0),
            ..Settings::default()
        };
        let with = evaluate(&cfg, 6, &set).unwrap();
        cfg.novelty.hold = 1.0;
        cfg.novelty.merge = false;
        let without = evaluate(&cfg, 6, &set).unwrap();
        let one_each = |r: &Report| r.walks.iter().filter(|w| w.one_each()).count();
        let false_foundings = |r: &Report| r.walks.iter().map(|w| w.false_foundings).sum::<usize>();
        assert!(
            one_each(&with) >= 4 && one_each(&without) <= 2,
            "{} vs {}",
            one_each(&with),
            one_each(&without)
        );
        assert!(false_foundings(&with) < false_foundings(&without));
        // Detection takes the persistence.
        assert_eq!(with.median_delay(), Some(cfg.novelty.persist as usize));
    }

    #[test]
    fn walk_settings_out_of_range_are_errors() {
        let ok = Settings::default();
        assert!(ok.validate().is_ok());
        for (bad, key) in [
            (
                Settings {
                    taught: 0,
                    ..ok.clone()
                },
                "taught",
            ),
            (
                Settings {
                    taught: 9,
                    ..ok.clone()
                },
                "taught",
            ),
            (
                Settings {
                    teach: 1,
                    ..ok.clone()
                },
                "teach",
            ),
            (
                Settings {
                    teach: TEACH_WALK + 1,
                    ..ok.clone()
                },
                "teach",
            ),
            (
                Settings {
                    views: (0.0, 0.5),
                    ..ok.clone()
                },
                "views",
            ),
            (
                Settings {
                    views: (0.6, 0.5),
                    ..ok.clone()
                },
                "views",
            ),
        ] {
            let e = evaluate(&Config::thesis(), 1, &bad)
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("walks {key}")), "{e}");
        }
    }
}
