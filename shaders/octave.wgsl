// One octave of the half-octave pyramid (SPEC §2.2) in one dispatch: a workgroup makes a
// 32x32 tile of the octave's grid (each of its NI invocations 1024 / NI outputs), every blur of the
// octave in workgroup memory, and writes the octave's two bands and the next octave's input:
//
//   E = B∗I (octave 0; later octaves read E as the octave before wrote it), O = B∗E,
//   H = B∗B∗O; laplace bands E − O and O − H, gauss bands E and O; E_next = H decimated.
//
// The twin of the CPU's streamed engine (src/cpu/stream.rs), stage for stage, but for H: the
// CPU forms T = B∗O and H = B∗T, this kernel H by the 9-tap B∗B in one pass (equal but for
// rounding: the GPU agrees with the CPU within SPEC §3's tolerance, not bit for bit). Borders are
// reflect-101 (the mirror without repeating the edge): the tile's halo is read with mirrored
// coordinates (by the first vertical pass, straight from the source), and since B is symmetric every stage computed on the mirrored halo equals the
// stage's mirror, so the halo of each stage is right too. Octave 0 reads the frame from the
// input buffer as the camera gave it: f32 bits, or 8- or 16-bit values packed four or two to a
// word, turned into f32 by a table the host fills with (v / 255) and (v / 65535) as f64 then
// rounded to f32 (the values the f64 → f32 path would give, bit for bit).
//
// z of the dispatch is the frame of the batch.

const T: i32 = 32;
// Invocations per workgroup, set per device when the pipeline is made (src/gpu/tuning.rs): 256
// on GPUs, 64 on CPU adapters (which run a workgroup as a loop over its SIMD vectors, so fewer
// invocations doing more each cost less). At least 48 (every stage's lines get a run) and a
// divisor of 1024 (whole shares of the tile's outputs, at most MAX_PER each).
override NI: i32 = 256;
const MAX_PER: i32 = 16;
// Side of the largest stage held: the tile plus a halo of 8 (octave 0's input: four blurs).
const S: i32 = 48;
const NONE: u32 = 0xffffffffu;

struct OctaveOp {
    // Source: input kind (0: f32 plane of `planes`, 1: u8 packed, 2: u16 packed, 3: f32 bits of
    // `input`), its offset (values) and frame stride (32-bit words) for the input buffer.
    kind: u32,
    src: u32,
    src_frame_words: u32,
    // Whether the source is I (octave 0: blur it first) or E itself (later octaves).
    blur_first: u32,
    // The octave's grid.
    w: u32,
    h: u32,
    // Outputs (planes offsets): band 2o, band 2o + 1 (NONE: no second band), E_next (NONE:
    // last octave) and its width.
    band_a: u32,
    band_b: u32,
    next: u32,
    next_w: u32,
    laplace: u32,
    frame_stride: u32,
}

@group(0) @binding(0) var<uniform> op: OctaveOp;
@group(0) @binding(1) var<storage, read_write> planes: array<f32>;
@group(0) @binding(2) var<storage, read> input: array<u32>;
@group(0) @binding(3) var<storage, read> lut: array<f32>;

// O (40²); E (44², octave 0); H (32²); a vertical pass (at most 44 x 48). 26 KiB in all
// (lavapipe allows 32).
var<workgroup> buf_a: array<f32, 1600>;
var<workgroup> buf_b: array<f32, 1936>;
var<workgroup> buf_c: array<f32, 1024>;
var<workgroup> tmp: array<f32, 2112>;

// reflect-101 for any position (the mirror extension is periodic, of period 2n − 2).
fn mirror(p: i32, n: i32) -> i32 {
    if p >= 0 && p < n {
        return p;
    }
    if n == 1 {
        return 0;
    }
    let period = 2 * n - 2;
    var q = p % period;
    if q < 0 {
        q += period;
    }
    if q >= n {
        q = period - q;
    }
    return q;
}

// The input kind, fixed when the pipeline is made (one pipeline per kind: the other cases are
// compiled out). 0: f32 plane of `planes`, 1: u8 packed, 2: u16 packed, 3: f32 bits of `input`.
override KIND: u32 = 0u;

fn source(frame: u32, x: i32, y: i32) -> f32 {
    let i = u32(y) * op.w + u32(x);
    switch KIND {
        case 1u: {
            let word = input[frame * op.src_frame_words + (op.src + i) / 4u];
            return lut[(word >> (8u * ((op.src + i) % 4u))) & 0xffu];
        }
        case 2u: {
            let word = input[frame * op.src_frame_words + (op.src + i) / 2u];
            return lut[256u + ((word >> (16u * ((op.src + i) % 2u))) & 0xffffu)];
        }
        case 3u: {
            return bitcast<f32>(input[frame * op.src_frame_words + op.src + i]);
        }
        default: {
            return planes[frame * op.frame_stride + op.src + i];
        }
    }
}

// One blur of a square stage of side `side` into the stage of side − 4: the vertical pass into
// `tmp`, then the horizontal pass, with the integer taps and one exact 1/256 at the end (the
// CPU's form). Each pass is a walk: an invocation takes a run of about (side − 4) / 5 outputs
// along one column (vertical) or one row (horizontal) and slides its five taps in registers,
// so each input is read about 1.5 times instead of five (on lavapipe every workgroup-memory
// access is a per-lane scalar load; on a GPU, consecutive invocations take consecutive columns
// or rows). A macro-like set, one function per buffer: naga 30 takes no pointer to workgroup
// memory as a parameter (`unrestricted_pointer_parameters` is unimplemented there), and a branch
// on the buffer inside the loops would cost every case on devices that run a workgroup's
// invocations as vector lanes. The barriers are in uniform control flow.

// The run of invocation `lid` among `lines` lines of `len` outputs: (line, first, end).
fn run_of(lines: i32, len: i32, lid: i32) -> vec3<i32> {
    let runs = NI / lines;
    let per = (len + runs - 1) / runs;
    let line = lid % lines;
    let first = min((lid / lines) * per, len);
    let end = select(first, min(first + per, len), lid / lines < runs);
    return vec3<i32>(line, first, end);
}

// The first vertical pass straight from the source (I, or E of a later octave), with mirrored
// coordinates: the stage of side `side` around the tile (x0, y0 its corner) is never copied
// into workgroup memory.
fn vertical_from_source(frame: u32, x0: i32, y0: i32, side: i32, lid: i32) {
    let w = i32(op.w);
    let h = i32(op.h);
    let run = run_of(side, side - 4, lid);
    if run.y < run.z {
        let c = run.x;
        let x = mirror(x0 + c, w);
        var v0 = source(frame, x, mirror(y0 + run.y, h));
        var v1 = source(frame, x, mirror(y0 + run.y + 1, h));
        var v2 = source(frame, x, mirror(y0 + run.y + 2, h));
        var v3 = source(frame, x, mirror(y0 + run.y + 3, h));
        for (var r = run.y; r < run.z; r++) {
            let v4 = source(frame, x, mirror(y0 + r + 4, h));
            tmp[r * side + c] = v0 + v4 + 4.0 * (v1 + v3) + 6.0 * v2;
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
        }
    }
    workgroupBarrier();
}

fn vertical_from_b(side: i32, lid: i32) {
    let run = run_of(side, side - 4, lid);
    if run.y < run.z {
        let c = run.x;
        var v0 = buf_b[run.y * side + c];
        var v1 = buf_b[(run.y + 1) * side + c];
        var v2 = buf_b[(run.y + 2) * side + c];
        var v3 = buf_b[(run.y + 3) * side + c];
        for (var r = run.y; r < run.z; r++) {
            let v4 = buf_b[(r + 4) * side + c];
            tmp[r * side + c] = v0 + v4 + 4.0 * (v1 + v3) + 6.0 * v2;
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
        }
    }
    workgroupBarrier();
}

// The horizontal pass over tmp (side − 4 rows of `side`) into a stage of side − 4.
fn horizontal_to_a(side: i32, lid: i32) {
    let out = side - 4;
    let run = run_of(out, out, lid);
    if run.y < run.z {
        let t = run.x * side;
        var v0 = tmp[t + run.y];
        var v1 = tmp[t + run.y + 1];
        var v2 = tmp[t + run.y + 2];
        var v3 = tmp[t + run.y + 3];
        for (var c = run.y; c < run.z; c++) {
            let v4 = tmp[t + c + 4];
            buf_a[run.x * out + c] = (v0 + v4 + 4.0 * (v1 + v3) + 6.0 * v2) * (1.0 / 256.0);
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
        }
    }
    workgroupBarrier();
}

fn horizontal_to_b(side: i32, lid: i32) {
    let out = side - 4;
    let run = run_of(out, out, lid);
    if run.y < run.z {
        let t = run.x * side;
        var v0 = tmp[t + run.y];
        var v1 = tmp[t + run.y + 1];
        var v2 = tmp[t + run.y + 2];
        var v3 = tmp[t + run.y + 3];
        for (var c = run.y; c < run.z; c++) {
            let v4 = tmp[t + c + 4];
            buf_b[run.x * out + c] = (v0 + v4 + 4.0 * (v1 + v3) + 6.0 * v2) * (1.0 / 256.0);
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
        }
    }
    workgroupBarrier();
}

// H = B∗(B∗O) in one pass: buf_a (side `side`) → buf_c (side − 8) by the 9-tap binomial
// B∗B = [1 8 28 56 70 56 28 8 1] / 256², vertical into `tmp`, then horizontal, one exact
// 1/65536 at the end (T = B∗O is never formed: one pass fewer through workgroup memory).
fn taps9(v0: f32, v1: f32, v2: f32, v3: f32, v4: f32, v5: f32, v6: f32, v7: f32, v8: f32) -> f32 {
    return (v0 + v8) + 8.0 * (v1 + v7) + 28.0 * (v2 + v6) + 56.0 * (v3 + v5) + 70.0 * v4;
}

fn blur2_a_to_c(side: i32, lid: i32) {
    let out = side - 8;
    let vr = run_of(side, out, lid);
    if vr.y < vr.z {
        let c = vr.x;
        var v0 = buf_a[vr.y * side + c];
        var v1 = buf_a[(vr.y + 1) * side + c];
        var v2 = buf_a[(vr.y + 2) * side + c];
        var v3 = buf_a[(vr.y + 3) * side + c];
        var v4 = buf_a[(vr.y + 4) * side + c];
        var v5 = buf_a[(vr.y + 5) * side + c];
        var v6 = buf_a[(vr.y + 6) * side + c];
        var v7 = buf_a[(vr.y + 7) * side + c];
        for (var r = vr.y; r < vr.z; r++) {
            let v8 = buf_a[(r + 8) * side + c];
            tmp[r * side + c] = taps9(v0, v1, v2, v3, v4, v5, v6, v7, v8);
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
            v4 = v5;
            v5 = v6;
            v6 = v7;
            v7 = v8;
        }
    }
    workgroupBarrier();
    let hr = run_of(out, out, lid);
    if hr.y < hr.z {
        let t = hr.x * side;
        var v0 = tmp[t + hr.y];
        var v1 = tmp[t + hr.y + 1];
        var v2 = tmp[t + hr.y + 2];
        var v3 = tmp[t + hr.y + 3];
        var v4 = tmp[t + hr.y + 4];
        var v5 = tmp[t + hr.y + 5];
        var v6 = tmp[t + hr.y + 6];
        var v7 = tmp[t + hr.y + 7];
        for (var c = hr.y; c < hr.z; c++) {
            let v8 = tmp[t + c + 8];
            buf_c[hr.x * out + c] = taps9(v0, v1, v2, v3, v4, v5, v6, v7, v8) * (1.0 / 65536.0);
            v0 = v1;
            v1 = v2;
            v2 = v3;
            v3 = v4;
            v4 = v5;
            v5 = v6;
            v6 = v7;
            v7 = v8;
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(NI, 1, 1)
fn octave(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lidx: u32,
) {
    let lid = i32(lidx);
    let frame = wid.z;
    let w = i32(op.w);
    let h = i32(op.h);
    let x0 = i32(wid.x) * T;
    let y0 = i32(wid.y) * T;
    // E (side 44, halo 6): B∗I from the source's 48² around the tile into buf_b (octave 0), or
    // read from the source where needed (later octaves). O = B∗E: buf_a (side 40, halo 4).
    if op.blur_first != 0u {
        vertical_from_source(frame, x0 - 8, y0 - 8, S, lid);
        horizontal_to_b(S, lid);
        vertical_from_b(S - 4, lid);
    } else {
        vertical_from_source(frame, x0 - 6, y0 - 6, S - 4, lid);
    }
    horizontal_to_a(S - 4, lid);
    let base = frame * op.frame_stride;
    let wide = op.band_b != NONE || op.next != NONE;
    var o_kept: array<f32, MAX_PER>;
    for (var k = 0; k < T * T / NI; k++) {
        let idx = lid + NI * k;
        let tx = idx % T;
        let ty = idx / T;
        let x = x0 + tx;
        let y = y0 + ty;
        let o = buf_a[(ty + 4) * (S - 8) + tx + 4];
        o_kept[k] = o;
        if x < w && y < h {
            var e: f32;
            if op.blur_first != 0u {
                e = buf_b[(ty + 6) * (S - 4) + tx + 6];
            } else {
                e = source(frame, x, y);
            }
            var a = e;
            if op.laplace != 0u {
                a = e - o;
            }
            planes[base + op.band_a + u32(y * w + x)] = a;
        }
    }
    if !wide {
        return;
    }
    // H = B∗B∗O (no barrier: the loop above only read buf_a and buf_b): buf_c (side 32).
    blur2_a_to_c(S - 8, lid);
    for (var k = 0; k < T * T / NI; k++) {
        let idx = lid + NI * k;
        let tx = idx % T;
        let ty = idx / T;
        let x = x0 + tx;
        let y = y0 + ty;
        let hv = buf_c[ty * T + tx];
        if x < w && y < h && op.band_b != NONE {
            var b = o_kept[k];
            if op.laplace != 0u {
                b = o_kept[k] - hv;
            }
            planes[base + op.band_b + u32(y * w + x)] = b;
        }
        if x < w && y < h && op.next != NONE && x % 2 == 0 && y % 2 == 0 {
            planes[base + op.next + u32((y / 2) * i32(op.next_w) + x / 2)] = hv;
        }
    }
}
