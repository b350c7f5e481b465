//! Rust twins of the WGSL structs in `shaders/` (bytemuck, identical field order and size: a
//! test checks the sizes against naga's layout of the shaders).

use bytemuck::{Pod, Zeroable};

/// `PlaneOp` of `pyramid.wgsl`: one blur / decimate / pyr_up stage.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct PlaneOp {
    pub src: u32,
    pub dst: u32,
    pub src_w: u32,
    pub src_h: u32,
    pub dst_w: u32,
    pub dst_h: u32,
    pub frame_stride: u32,
    /// 1: same grid, 2: keep even rows and columns.
    pub step: u32,
}

/// `OctaveOp` of `octave.wgsl`: one octave of the fused half-octave pyramid.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct OctaveOp {
    /// 0: f32 plane of `planes`; 1: u8 packed; 2: u16 packed; 3: f32 bits of `input`.
    pub kind: u32,
    pub src: u32,
    pub src_frame_words: u32,
    pub blur_first: u32,
    pub w: u32,
    pub h: u32,
    pub band_a: u32,
    pub band_b: u32,
    pub next: u32,
    pub next_w: u32,
    pub laplace: u32,
    pub frame_stride: u32,
}

/// Input kinds of [`OctaveOp::kind`].
pub const KIND_U8: u32 = 1;
/// See [`KIND_U8`].
pub const KIND_U16: u32 = 2;
/// See [`KIND_U8`].
pub const KIND_F32: u32 = 3;

/// `Params` of `autocorr.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Params {
    pub frame_stride: u32,
    pub num_bands: u32,
    pub num_tiles: u32,
    pub num_mtiles: u32,
    pub masks: u32,
    pub radius: i32,
    pub use_mean: u32,
    pub frames: u32,
}

/// `Band` of `autocorr.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Band {
    pub a: u32,
    pub b: u32,
    pub w: u32,
    pub h: u32,
    pub x0: u32,
    pub y0: u32,
    pub rw: u32,
    pub rh: u32,
    pub first_tile: u32,
    pub num_tiles: u32,
    pub first_mtile: u32,
    pub num_mtiles: u32,
}

/// `Tile` of `autocorr.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Tile {
    pub band: u32,
    /// Mask tile: first column of the reference region; mean tile: first pixel (row-major).
    pub x: u32,
    /// Mask tile: first row of the reference region; mean tile: 0.
    pub y: u32,
    /// Mask tile: rows; mean tile: pixels.
    pub n: u32,
}

/// `NONE` of `autocorr.wgsl`: a band that is one plane, not a difference.
pub const NONE: u32 = u32::MAX;
/// `CHUNK` of `autocorr.wgsl`: masks per workgroup.
pub const CHUNK: u32 = 40;
/// `WG` of `autocorr.wgsl`: invocations per workgroup.
pub const WG: u32 = 64;

/// The Rust twins by WGSL struct name and size, for the layout test.
#[cfg(test)]
pub const TWINS: &[(&str, usize)] = &[
    ("PlaneOp", std::mem::size_of::<PlaneOp>()),
    ("OctaveOp", std::mem::size_of::<OctaveOp>()),
    ("Params", std::mem::size_of::<Params>()),
    ("Band", std::mem::size_of::<Band>()),
    ("Tile", std::mem::size_of::<Tile>()),
];
