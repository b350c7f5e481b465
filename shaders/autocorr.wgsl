// Autocorrelation sums (SPEC §3.2) of every band of every frame, in f32, without atomics:
// `tile_sums` gives one partial sum per (tile, mask). A tile is a block of the band's reference
// region, WG columns by up to TILE_ROWS rows: each invocation walks down one column with the
// (2r+1)² window in registers, reading one new window row per point (2r + 1 loads, not
// (2r + 1)²), then the workgroup adds its invocations' sums by a fixed pairwise order. The host
// reads the partials back and adds each band's tiles in tile order in f64, so results are
// deterministic and a frame gives the same numbers alone or in any batch. Band means for ACV
// come from `tile_means` + `reduce_means` (a pairwise tree over the mean tiles) before the sums.
//
// A band is read as planes[a] − planes[b] (b = NONE: planes[a] alone; laplace bands are the
// difference of two pyramid planes), minus its mean when ACV asks, and 0 outside (zero border).
// A mask is (order, i1, i2): indices of its displacements in the (2r+1)² window, row-major; the
// table comes from Rust (src/masks.rs), with Σ b² appended as one more "mask" for rms.

const NONE: u32 = 0xffffffffu;
// Masks per invocation: one chunk covers the 35 of 3x3; 5x5 is split over workgroups (z).
const CHUNK: u32 = 40u;
const WG: u32 = 64u;

struct Params {
    frame_stride: u32,
    num_bands: u32,
    num_tiles: u32,
    num_mtiles: u32,
    // Masks including the rms slot: the stride of partial and final sums.
    masks: u32,
    radius: i32,
    use_mean: u32,
    // Frames in the batch (mean partials follow the mask partials of all frames).
    frames: u32,
}

struct Band {
    a: u32,
    b: u32,
    w: u32,
    h: u32,
    // The reference region: origin and size (valid: [r, h−r) x [r, w−r); zero: the whole band).
    x0: u32,
    y0: u32,
    rw: u32,
    rh: u32,
    first_tile: u32,
    num_tiles: u32,
    first_mtile: u32,
    num_mtiles: u32,
}

// A mask tile: columns [x, x + WG) of the band's reference region (those inside it), rows
// [y, y + n). A mean tile: pixels [x, x + n) of the whole band, row-major (y unused).
struct Tile {
    band: u32,
    x: u32,
    y: u32,
    n: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> planes: array<f32>;
@group(0) @binding(2) var<storage, read> bands: array<Band>;
@group(0) @binding(3) var<storage, read> tiles: array<Tile>;
@group(0) @binding(4) var<storage, read> masks: array<vec4<i32>>;
@group(0) @binding(5) var<storage, read_write> means: array<f32>;
@group(0) @binding(6) var<storage, read_write> partials: array<f32>;

// The invocations' sums, WG rows of CHUNK + 1 (the odd stride keeps a row's stores and a mask's
// reads on distinct banks).
const SUMS_STRIDE: u32 = 41u;
var<workgroup> shared_sums: array<f32, 2624>; // WG * SUMS_STRIDE

// What the configuration makes of a band read, fixed when the pipeline is made (the branches
// not taken are compiled out): zero outside the band (`border = "zero"`; the valid border never
// reads outside), bands that are a difference of two planes (the staged path's laplace bands),
// the mean subtracted (acv).
override ZERO_BORDER: bool = true;
override DIFFERENCE: bool = true;
override CENTRED: bool = true;
// The mask chunk this pipeline sums; NONE: the workgroup's z (one pipeline for all chunks). The
// host gives each chunk of the specialised kernel a pipeline of its own, so the chunk `switch`
// folds to one case (lavapipe runs every case of a switch it cannot fold as masked vector code).
override CHUNK_ID: u32 = 0xffffffffu;

fn band_value(bd: Band, frame: u32, y: i32, x: i32, mean: f32) -> f32 {
    if ZERO_BORDER && (y < 0 || x < 0 || y >= i32(bd.h) || x >= i32(bd.w)) {
        return 0.0;
    }
    let idx = u32(y) * bd.w + u32(x);
    let base = frame * p.frame_stride;
    var v = planes[base + bd.a + idx];
    if DIFFERENCE && bd.b != NONE {
        v -= planes[base + bd.b + idx];
    }
    if CENTRED {
        v -= mean;
    }
    return v;
}

// A window is an array<f32, 36>: the generic kernel uses (2r+1)² ≤ 25 of it; the host sizes the
// specialised one's for its rows per step ((2r + rows) · (2r + 1), src/gpu/shaders.rs).
//
// The window's rows 1 ..= 2r for the centre (y − 1, x): band rows y − r .. y + r − 1, row-major
// (the host may replace the loop by straight-line loads for its radius, like `accumulate`).
fn load_window(
    win: ptr<function, array<f32, 36>>,
    bd: Band,
    frame: u32,
    y: i32,
    x: i32,
    mean: f32,
    r: i32,
) {
    // BEGIN GENERIC WINDOW
    let side = 2 * r + 1;
    for (var dy = -r; dy < r; dy++) {
        for (var dx = -r; dx <= r; dx++) {
            (*win)[(dy + r + 1) * side + dx + r] = band_value(bd, frame, y + dy, x + dx, mean);
        }
    }
    // END GENERIC WINDOW
}

// Moves the window down one row to the centre (y, x): rows 1 ..= 2r up by one, band row y + r
// loaded as the last.
fn slide_window(
    win: ptr<function, array<f32, 36>>,
    bd: Band,
    frame: u32,
    y: i32,
    x: i32,
    mean: f32,
    r: i32,
) {
    // BEGIN GENERIC SLIDE
    let side = 2 * r + 1;
    for (var i = 0; i < 2 * r * side; i++) {
        (*win)[i] = (*win)[i + side];
    }
    for (var dx = -r; dx <= r; dx++) {
        (*win)[2 * r * side + dx + r] = band_value(bd, frame, y + r, x + dx, mean);
    }
    // END GENERIC SLIDE
}

// The products of one reference point for the masks m0 .. m0 + mcount (chunk `chunk`) of the
// table, added to acc. This generic form reads the table from the masks buffer; the host
// replaces the block between the BEGIN/END markers with straight-line code generated from the
// same table (src/gpu/shaders.rs), so the window and the sums stay in registers.
fn accumulate(
    win: ptr<function, array<f32, 36>>,
    acc: ptr<function, array<f32, CHUNK>>,
    chunk: u32,
    m0: u32,
    mcount: u32,
    centre: i32,
) {
    // BEGIN GENERIC MASKS
    let c = (*win)[centre];
    for (var m = 0u; m < CHUNK; m++) {
        if m < mcount {
            let mk = masks[m0 + m];
            var v = c;
            if mk.x >= 1 {
                v *= (*win)[mk.y];
            }
            if mk.x >= 2 {
                v *= (*win)[mk.z];
            }
            (*acc)[m] += v;
        }
    }
    // END GENERIC MASKS
}

// The walk down one column over n reference points from the centre (y, x), the window's first
// rows loaded. The generic form slides one row per point; the host's specialised form (like
// `accumulate`) slides several rows per step and adds their products to each sum at once.
fn walk(
    win: ptr<function, array<f32, 36>>,
    acc: ptr<function, array<f32, CHUNK>>,
    bd: Band,
    frame: u32,
    y: i32,
    x: i32,
    mean: f32,
    n: i32,
    chunk: u32,
    m0: u32,
    mcount: u32,
) {
    // BEGIN GENERIC WALK
    let r = p.radius;
    let centre = r * (2 * r + 1) + r;
    for (var k = 0; k < n; k++) {
        slide_window(win, bd, frame, y + k, x, mean, r);
        accumulate(win, acc, chunk, m0, mcount, centre);
    }
    // END GENERIC WALK
}

@compute @workgroup_size(64, 1, 1)
fn tile_sums(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    // BEGIN SUBGROUP BUILTINS
    // END SUBGROUP BUILTINS
) {
    // BEGIN TILE SUMS
    let tile = tiles[wid.x];
    let frame = wid.y;
    let bd = bands[tile.band];
    var mean = 0.0;
    if p.use_mean != 0u {
        mean = means[frame * p.num_bands + tile.band];
    }
    let chunk = select(CHUNK_ID, wid.z, CHUNK_ID == NONE);
    let m0 = chunk * CHUNK;
    let mcount = min(CHUNK, p.masks - m0);
    var acc: array<f32, CHUNK>;
    // Consecutive invocations on consecutive columns, so a row's loads are contiguous.
    if tile.x + lid < bd.rw {
        let x = i32(bd.x0 + tile.x + lid);
        let y = i32(bd.y0 + tile.y);
        var win: array<f32, 36>;
        load_window(&win, bd, frame, y, x, mean, p.radius);
        walk(&win, &acc, bd, frame, y, x, mean, i32(tile.n), chunk, m0, mcount);
    }
    // The workgroup's sums per mask (the host may use the device's subgroup additions instead,
    // src/gpu/shaders.rs).
    // BEGIN REDUCE
    for (var m = 0u; m < CHUNK; m++) {
        shared_sums[lid * SUMS_STRIDE + m] = acc[m];
    }
    workgroupBarrier();
    // Invocation m adds mask m's WG sums: eight runs of eight, pairwise within and across runs.
    if lid < mcount {
        var runs: array<f32, 8>;
        for (var g = 0u; g < 8u; g++) {
            var v: array<f32, 8>;
            for (var j = 0u; j < 8u; j++) {
                v[j] = shared_sums[(g * 8u + j) * SUMS_STRIDE + lid];
            }
            runs[g] = ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]));
        }
        let total = ((runs[0] + runs[1]) + (runs[2] + runs[3]))
            + ((runs[4] + runs[5]) + (runs[6] + runs[7]));
        partials[(frame * p.num_tiles + wid.x) * p.masks + m0 + lid] = total;
    }
    // END REDUCE
    // END TILE SUMS
}

// Partial sums of a band's pixels (all h·w of them) per mean tile.
@compute @workgroup_size(64, 1, 1)
fn tile_means(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let tile = tiles[p.num_tiles + wid.x];
    let frame = wid.y;
    let bd = bands[tile.band];
    var acc = 0.0;
    for (var q = lid; q < tile.n; q += WG) {
        let t = tile.x + q;
        acc += band_value(bd, frame, i32(t / bd.w), i32(t % bd.w), 0.0);
    }
    shared_sums[lid] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if lid < s {
            shared_sums[lid] += shared_sums[lid + s];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        // Mean partials follow the mask partials of all frames.
        partials[p.num_tiles * p.masks * p.frames + frame * p.num_mtiles + wid.x] = shared_sums[0];
    }
}

// The mean of each band: its mean-tile partials added by a pairwise tree (a cascade: each
// partial merges with the stack's top while they cover equal spans), over h·w.
@compute @workgroup_size(64, 1, 1)
fn reduce_means(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    if lid != 0u {
        return;
    }
    let band = wid.x;
    let frame = wid.y;
    let bd = bands[band];
    let off = p.num_tiles * p.masks * p.frames + frame * p.num_mtiles + bd.first_mtile;
    var stack: array<f32, 32>;
    var span: array<u32, 32>;
    var top = 0u;
    for (var t = 0u; t < bd.num_mtiles; t++) {
        var v = partials[off + t];
        var n = 1u;
        while top > 0u && span[top - 1u] == n {
            top -= 1u;
            v = stack[top] + v;
            n *= 2u;
        }
        stack[top] = v;
        span[top] = n;
        top += 1u;
    }
    var s = 0.0;
    while top > 0u {
        top -= 1u;
        s = stack[top] + s;
    }
    means[frame * p.num_bands + band] = s / f32(bd.w * bd.h);
}
