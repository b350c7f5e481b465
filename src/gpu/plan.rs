//! The device-independent layout of one frame: where every pyramid plane lives in the planes
//! buffer, the stages that fill them, the bands as (plane − plane), and the tiles the sums run
//! over. It mirrors the CPU pyramid (src/pyramid.rs) stage by stage.

use super::uniforms::{Band, OctaveOp, PlaneOp, Tile, CHUNK, NONE, WG};
use crate::config::{Border, FeatureConfig, FeatureKind, Filter, Intensity, ScaleDist};
use crate::masks::window_index;
use crate::spec::FeatureSpec;

/// Pixels per mean tile of the sums: 64 per invocation (each adds its share in f32, the
/// workgroup's tree adds the shares, the host adds the tiles in f64).
pub const TILE_PIXELS: u32 = WG * 64;

/// Rows of a mask tile (WG columns): each invocation walks this many reference points down its
/// column, the window's first 2r rows loaded once per walk.
pub const TILE_ROWS: u32 = 64;

/// Side of an octave kernel's tile (`shaders/octave.wgsl`'s `T`).
pub const OCTAVE_TILE: u32 = 32;

/// How the sums kernel reads a band value, fixed per configuration (`autocorr.wgsl`'s
/// override constants): the branches a configuration never takes are compiled out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BandReads {
    /// `border = "zero"`: reads outside the band are 0 (the valid border never reads outside).
    pub zero_border: bool,
    /// Some band is a difference of two planes (the staged path's Laplacian bands).
    pub difference: bool,
    /// The band mean is subtracted (`features = "acv"`).
    pub centred: bool,
}

impl BandReads {
    /// What `cfg`'s layouts need, whatever the frame size.
    pub fn of(cfg: &FeatureConfig) -> BandReads {
        let fused = cfg.scale_dist == ScaleDist::HalfOctave && cfg.subsample == 0;
        BandReads {
            zero_border: cfg.border == Border::Zero,
            difference: cfg.filter == Filter::Laplace && !fused,
            centred: cfg.features == FeatureKind::Acv,
        }
    }
}

/// Which shader entry point a stage runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpKind {
    Blur,
    Decimate,
    PyrUp,
}

/// The layout of one frame (every frame of a batch has the same, `frame_stride` apart).
#[derive(Clone, Debug)]
pub struct Layout {
    /// f32 values per frame in the planes buffer.
    pub frame_stride: u32,
    /// The uploaded (cropped) image: in the input buffer for the fused path, else at offset 0
    /// of the planes.
    pub input: (usize, usize),
    /// The fused path (half-octave spacing without subsampling): one octave kernel per octave,
    /// reading the frame from the input buffer as the camera gave it.
    pub octaves: Vec<OctaveOp>,
    /// The staged path (the rest): one dispatch per blur / decimate / pyrUp stage.
    pub ops: Vec<(OpKind, PlaneOp)>,
    pub bands: Vec<Band>,
    /// Mask tiles, then mean tiles.
    pub tiles: Vec<Tile>,
    pub num_tiles: u32,
    pub num_mtiles: u32,
    /// Per mask (order, window index 1, window index 2, 0); Σ b² last with `intensity = "rms"`.
    pub masks: Vec<[i32; 4]>,
    /// Workgroups along z: mask chunks of [`CHUNK`].
    pub chunks: u32,
    pub use_mean: bool,
}

struct Alloc(u32);

impl Alloc {
    fn plane(&mut self, (w, h): (usize, usize)) -> u32 {
        let off = self.0;
        self.0 += (w * h) as u32;
        off
    }
}

fn op(src: u32, dst: u32, s: (usize, usize), d: (usize, usize), step: u32) -> PlaneOp {
    PlaneOp {
        src,
        dst,
        src_w: s.0 as u32,
        src_h: s.1 as u32,
        dst_w: d.0 as u32,
        dst_h: d.1 as u32,
        frame_stride: 0,
        step,
    }
}

fn half((w, h): (usize, usize)) -> (usize, usize) {
    (w.div_ceil(2), h.div_ceil(2))
}

impl Layout {
    /// The layout of `spec`'s frames.
    pub fn new(spec: &FeatureSpec) -> Layout {
        let cfg = &spec.config;
        let [l, r, t, b] = cfg.crop.map(|v| v as usize);
        let input = (spec.input.0 - l - r, spec.input.1 - t - b);
        let mut alloc = Alloc(0);
        let mut ops = Vec::new();
        let mut cur = alloc.plane(input);
        let mut size = input;
        // Subsampling: pyr_down halvings (SPEC §1).
        for _ in 0..cfg.subsample {
            let next = alloc.plane(half(size));
            ops.push((OpKind::Blur, op(cur, next, size, half(size), 2)));
            cur = next;
            size = half(size);
        }
        debug_assert_eq!(size, spec.base);
        let laplace = cfg.filter == Filter::Laplace;
        let scales = spec.bands.len();
        let mut band_planes: Vec<(u32, u32)> = Vec::with_capacity(scales);
        let mut octaves = Vec::new();
        let fused = cfg.scale_dist == ScaleDist::HalfOctave && cfg.subsample == 0;
        if fused {
            // The input lives in its own buffer: the planes hold only bands and octave inputs.
            alloc = Alloc(0);
        }
        match cfg.scale_dist {
            ScaleDist::HalfOctave if fused => {
                let mut src = NONE;
                for o in 0..scales.div_ceil(2) {
                    let s = spec.bands[2 * o];
                    let a = alloc.plane(s);
                    let b = match 2 * o + 1 < scales {
                        true => alloc.plane(s),
                        false => NONE,
                    };
                    let next = match 2 * o + 2 < scales {
                        true => alloc.plane(half(s)),
                        false => NONE,
                    };
                    band_planes.push((a, NONE));
                    if b != NONE {
                        band_planes.push((b, NONE));
                    }
                    octaves.push(OctaveOp {
                        kind: if o == 0 { 3 } else { 0 },
                        src: if o == 0 { 0 } else { src },
                        src_frame_words: (input.0 * input.1) as u32,
                        blur_first: (o == 0) as u32,
                        w: s.0 as u32,
                        h: s.1 as u32,
                        band_a: a,
                        band_b: b,
                        next,
                        next_w: half(s).0 as u32,
                        laplace: laplace as u32,
                        frame_stride: 0,
                    });
                    src = next;
                }
            }
            ScaleDist::HalfOctave => {
                // G_0 = B∗I.
                let mut g = alloc.plane(size);
                ops.push((OpKind::Blur, op(cur, g, size, size, 1)));
                for k in 0..scales {
                    let last = k + 1 == scales;
                    let s = spec.bands[k];
                    let odd = k % 2 == 1;
                    match (laplace, odd) {
                        (true, false) => {
                            let n1 = alloc.plane(s);
                            ops.push((OpKind::Blur, op(g, n1, s, s, 1)));
                            band_planes.push((g, n1));
                            g = n1;
                        }
                        (true, true) => {
                            let n1 = alloc.plane(s);
                            ops.push((OpKind::Blur, op(g, n1, s, s, 1)));
                            let n2 = alloc.plane(s);
                            ops.push((OpKind::Blur, op(n1, n2, s, s, 1)));
                            band_planes.push((g, n2));
                            if !last {
                                let next = alloc.plane(half(s));
                                ops.push((OpKind::Decimate, op(n2, next, s, half(s), 2)));
                                g = next;
                            }
                        }
                        (false, odd) => {
                            band_planes.push((g, NONE));
                            if !last {
                                if odd {
                                    let n1 = alloc.plane(s);
                                    ops.push((OpKind::Blur, op(g, n1, s, s, 1)));
                                    let next = alloc.plane(half(s));
                                    ops.push((OpKind::Blur, op(n1, next, s, half(s), 2)));
                                    g = next;
                                } else {
                                    let next = alloc.plane(s);
                                    ops.push((OpKind::Blur, op(g, next, s, s, 1)));
                                    g = next;
                                }
                            }
                        }
                    }
                }
            }
            ScaleDist::Octave => {
                let mut g = cur;
                for k in 0..scales {
                    let last = k + 1 == scales;
                    let s = spec.bands[k];
                    let mut next = NONE;
                    if laplace || !last {
                        next = alloc.plane(half(s));
                        ops.push((OpKind::Blur, op(g, next, s, half(s), 2)));
                    }
                    if laplace {
                        let up = alloc.plane(s);
                        ops.push((OpKind::PyrUp, op(next, up, half(s), s, 1)));
                        band_planes.push((g, up));
                    } else {
                        band_planes.push((g, NONE));
                    }
                    g = next;
                }
            }
        }
        let frame_stride = alloc.0.max(1);
        for (_, o) in &mut ops {
            o.frame_stride = frame_stride;
        }
        for o in &mut octaves {
            o.frame_stride = frame_stride;
        }

        // Bands and tiles.
        let rad = cfg.grid.radius();
        let use_mean = cfg.features == FeatureKind::Acv;
        let mut bands = Vec::with_capacity(scales);
        let mut tiles = Vec::new();
        let mut mtiles = Vec::new();
        for (i, (&(w, h), &(a, bp))) in spec.bands.iter().zip(&band_planes).enumerate() {
            let (x0, y0, rw, rh) = match cfg.border {
                Border::Valid => (rad, rad, w - 2 * rad, h - 2 * rad),
                Border::Zero => (0, 0, w, h),
            };
            let first_tile = tiles.len() as u32;
            push_mask_tiles(&mut tiles, i as u32, rw as u32, rh as u32);
            let first_mtile = mtiles.len() as u32;
            if use_mean {
                push_mean_tiles(&mut mtiles, i as u32, (w * h) as u32);
            }
            bands.push(Band {
                a,
                b: bp,
                w: w as u32,
                h: h as u32,
                x0: x0 as u32,
                y0: y0 as u32,
                rw: rw as u32,
                rh: rh as u32,
                first_tile,
                num_tiles: tiles.len() as u32 - first_tile,
                first_mtile,
                num_mtiles: mtiles.len() as u32 - first_mtile,
            });
        }
        let (num_tiles, num_mtiles) = (tiles.len() as u32, mtiles.len() as u32);
        tiles.extend(mtiles);

        // The pipeline was specialised from the configuration alone: hold the layout to it.
        let reads = BandReads::of(cfg);
        debug_assert!(reads.difference || bands.iter().all(|b| b.b == NONE));
        debug_assert_eq!(reads.centred, use_mean);

        let masks = mask_rows(cfg);
        let chunks = (masks.len() as u32).div_ceil(CHUNK);
        Layout {
            frame_stride,
            input,
            octaves,
            ops,
            bands,
            tiles,
            num_tiles,
            num_mtiles,
            masks,
            chunks,
            use_mean,
        }
    }
}

/// Blocks of WG columns by up to TILE_ROWS rows covering a reference region of rw x rh.
fn push_mask_tiles(tiles: &mut Vec<Tile>, band: u32, rw: u32, rh: u32) {
    for y in (0..rh).step_by(TILE_ROWS as usize) {
        for x in (0..rw).step_by(WG as usize) {
            let n = TILE_ROWS.min(rh - y);
            tiles.push(Tile { band, x, y, n });
        }
    }
}

/// Runs of TILE_PIXELS pixels covering a band of `count` pixels.
fn push_mean_tiles(tiles: &mut Vec<Tile>, band: u32, count: u32) {
    for x in (0..count).step_by(TILE_PIXELS as usize) {
        let n = TILE_PIXELS.min(count - x);
        tiles.push(Tile { band, x, y: 0, n });
    }
}

/// The mask table as the shader reads it: per mask (order, window index of a_1, of a_2, 0), from
/// [`crate::masks::mask_table`]; with `intensity = "rms"`, Σ b² (order 1 at the centre) last.
pub fn mask_rows(cfg: &FeatureConfig) -> Vec<[i32; 4]> {
    let rad = cfg.grid.radius();
    let mut masks: Vec<[i32; 4]> = crate::masks::mask_table(cfg.grid, &cfg.orders)
        .iter()
        .map(|m| {
            let idx: Vec<i32> = m
                .disps
                .iter()
                .map(|&d| window_index(rad, d) as i32)
                .collect();
            [
                m.order() as i32,
                idx.first().copied().unwrap_or(0),
                idx.get(1).copied().unwrap_or(0),
                0,
            ]
        })
        .collect();
    if cfg.intensity == Intensity::Rms {
        masks.push([1, window_index(rad, (0, 0)) as i32, 0, 0]);
    }
    masks
}
