// Pyramid stages (SPEC §2) in f32: the 5-tap binomial blur B = [1, 4, 6, 4, 1] / 16 with the
// reflect-101 border (rows, then columns, as the CPU path), optionally keeping only even rows and
// columns (pyr_down); decimation; and OpenCV's pyrUp. One invocation per output pixel; the
// workgroup's z index is the frame of the batch. Planes of all frames live in one buffer, frame f
// at f * frame_stride.

struct PlaneOp {
    src: u32,
    dst: u32,
    src_w: u32,
    src_h: u32,
    dst_w: u32,
    dst_h: u32,
    frame_stride: u32,
    // 1: same grid, 2: keep even rows and columns.
    step: u32,
}

@group(0) @binding(0) var<uniform> op: PlaneOp;
@group(0) @binding(1) var<storage, read_write> planes: array<f32>;

// reflect-101: ... c b | a b c ... | b a ... (the edge sample is not repeated), for the
// positions a 5-tap kernel reaches (p in [−2, n + 1]); one reflection suffices for n ≥ 2.
fn reflect101(p: i32, n: i32) -> i32 {
    if n == 1 {
        return 0;
    }
    var q = abs(p);
    if q >= n {
        q = abs(2 * n - 2 - q);
    }
    return q;
}

const B5 = array<f32, 5>(0.0625, 0.25, 0.375, 0.25, 0.0625);

@compute @workgroup_size(8, 8, 1)
fn blur(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= op.dst_w || gid.y >= op.dst_h {
        return;
    }
    let base = gid.z * op.frame_stride;
    let w = i32(op.src_w);
    let h = i32(op.src_h);
    let cx = i32(gid.x * op.step);
    let cy = i32(gid.y * op.step);
    var cols: array<i32, 5>;
    for (var i = 0; i < 5; i++) {
        cols[i] = reflect101(cx + i - 2, w);
    }
    var acc = 0.0;
    for (var j = 0; j < 5; j++) {
        let row = base + op.src + u32(reflect101(cy + j - 2, h) * w);
        var hsum = 0.0;
        for (var i = 0; i < 5; i++) {
            hsum += B5[i] * planes[row + u32(cols[i])];
        }
        acc += B5[j] * hsum;
    }
    planes[base + op.dst + gid.y * op.dst_w + gid.x] = acc;
}

@compute @workgroup_size(8, 8, 1)
fn decimate(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= op.dst_w || gid.y >= op.dst_h {
        return;
    }
    let base = gid.z * op.frame_stride;
    planes[base + op.dst + gid.y * op.dst_w + gid.x] =
        planes[base + op.src + 2u * gid.y * op.src_w + 2u * gid.x];
}

// One source row expanded to output column x: even x = 2j: s[j−1] + 6 s[j] + s[j+1]; odd
// x = 2j+1: 4 (s[j] + s[j+1]); s[−1] = s[1] (reflect-101), s[n] = s[n−1] (OpenCV repeats the last).
fn expand(row: u32, x: u32) -> f32 {
    let n = op.src_w;
    let j = x / 2u;
    let s = planes[row + j];
    var next = s;
    if j + 1u < n {
        next = planes[row + j + 1u];
    }
    if x % 2u == 1u {
        return 4.0 * (s + next);
    }
    var prev = s;
    if j > 0u {
        prev = planes[row + j - 1u];
    } else if n > 1u {
        prev = planes[row + 1u];
    }
    return prev + 6.0 * s + next;
}

// OpenCV pyrUp(src, dstsize = (dst_w, dst_h)): zeros inserted, filtered with 4·B⊗B.
@compute @workgroup_size(8, 8, 1)
fn pyr_up(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= op.dst_w || gid.y >= op.dst_h {
        return;
    }
    let base = gid.z * op.frame_stride + op.src;
    let sh = op.src_h;
    let i = gid.y / 2u;
    var next_i = i;
    if i + 1u < sh {
        next_i = i + 1u;
    }
    let cur = expand(base + i * op.src_w, gid.x);
    let next = expand(base + next_i * op.src_w, gid.x);
    var v: f32;
    if gid.y % 2u == 1u {
        v = 4.0 * (cur + next);
    } else {
        var prev_i = i;
        if i > 0u {
            prev_i = i - 1u;
        } else if sh > 1u {
            prev_i = 1u;
        }
        let prev = expand(base + prev_i * op.src_w, gid.x);
        v = prev + 6.0 * cur + next;
    }
    planes[gid.z * op.frame_stride + op.dst + gid.y * op.dst_w + gid.x] = v * (1.0 / 64.0);
}
