// A plain-JavaScript decoder of EXT_meshopt_compression, for pages whose
// Content-Security-Policy forbids compiling WebAssembly (meshoptimizer's own decoder,
// vendor/three/addons/libs/meshopt_decoder.module.js, is WebAssembly only).
//
// It has the interface GLTFLoader.setMeshoptDecoder() expects ({supported, ready,
// decodeGltfBuffer}) and decodes what facesdk writes: the vertex codec's version 0
// (header 0xa0, the one the extension's decoders must know), the index buffer codec
// (0xe0, 0xe1), the index sequence codec (0xd0, 0xd1) and the NONE filter. Anything
// else throws an Error that says what. The formats are meshoptimizer's
// (src/vertexcodec.cpp, src/indexcodec.cpp), described in the glTF extension's spec.

const BYTE_GROUP = 16;
const VERTEX_BLOCK_BYTES = 8192;
const VERTEX_BLOCK_MAX = 256;
const TAIL_MIN_V0 = 32;
const BITS_V0 = [0, 2, 4, 8];

function fail(what) {
  throw new Error(`meshopt (JavaScript decoder): ${what}`);
}

// One group of 16 bytes packed at `bits` bits each (2 or 4; 0 is all zeros, 8 is
// verbatim); a value of all ones is an escape: the byte follows the packed ones.
function decodeGroup(src, pos, out, at, bits) {
  if (bits === 0) {
    out.fill(0, at, at + BYTE_GROUP);
    return pos;
  }
  if (bits === 8) {
    out.set(src.subarray(pos, pos + BYTE_GROUP), at);
    return pos + BYTE_GROUP;
  }
  const perByte = 8 / bits;
  const sentinel = (1 << bits) - 1;
  let extra = pos + BYTE_GROUP / perByte;
  for (let i = 0; i < BYTE_GROUP; i++) {
    const byte = src[pos + Math.floor(i / perByte)];
    const shift = 8 - bits * (1 + (i % perByte));
    const v = (byte >> shift) & sentinel;
    if (v === sentinel) {
      out[at + i] = src[extra++];
    } else {
      out[at + i] = v;
    }
  }
  return extra;
}

// `size` bytes (a multiple of 16) of one byte plane: a header of 2 bits per group (the
// group's bit width), then the groups.
function decodeBytes(src, pos, end, out, size) {
  const groups = size / BYTE_GROUP;
  const header = pos;
  pos += Math.ceil(groups / 4);
  if (pos > end) fail("the vertex data is truncated");
  for (let g = 0; g < groups; g++) {
    if (pos + 24 > end) fail("the vertex data is truncated");
    const bits = BITS_V0[(src[header + (g >> 2)] >> ((g & 3) * 2)) & 3];
    pos = decodeGroup(src, pos, out, g * BYTE_GROUP, bits);
  }
  return pos;
}

export function decodeVertexBuffer(target, count, size, src) {
  if (size <= 0 || size > 256 || size % 4 !== 0) fail(`vertex size ${size}`);
  if (src.length < 1 || (src[0] & 0xf0) !== 0xa0) fail("not vertex data (header)");
  if ((src[0] & 0x0f) !== 0) fail(`vertex codec version ${src[0] & 0x0f} (this decoder knows 0)`);
  const tailPad = Math.max(size, TAIL_MIN_V0);
  if (src.length < 1 + tailPad) fail("the vertex data is truncated");
  const last = src.slice(src.length - size);
  const end = src.length - tailPad;
  const blockSize = Math.min((Math.floor(VERTEX_BLOCK_BYTES / size) & ~(BYTE_GROUP - 1)), VERTEX_BLOCK_MAX);
  const plane = new Uint8Array(VERTEX_BLOCK_MAX);
  let pos = 1;
  for (let first = 0; first < count; first += blockSize) {
    const n = Math.min(blockSize, count - first);
    const aligned = (n + BYTE_GROUP - 1) & ~(BYTE_GROUP - 1);
    for (let k = 0; k < size; k++) {
      pos = decodeBytes(src, pos, src.length, plane, aligned);
      // Each byte is the zigzag-coded difference from the same byte of the vertex before.
      let p = last[k];
      let o = first * size + k;
      for (let i = 0; i < n; i++, o += size) {
        const z = plane[i];
        p = (p + ((z >> 1) ^ -(z & 1))) & 0xff;
        target[o] = p;
      }
      last[k] = p;
    }
  }
  if (pos !== end) fail("the vertex data has bytes left over");
}

function vbyte(src, state) {
  let pos = state.pos;
  const lead = src[pos++];
  if (lead < 128) {
    state.pos = pos;
    return lead;
  }
  let result = lead & 127;
  let shift = 7;
  for (let i = 0; i < 4; i++) {
    const group = src[pos++];
    result |= (group & 127) << shift;
    shift += 7;
    if (group < 128) break;
  }
  state.pos = pos;
  return result >>> 0;
}

function delta(v) {
  return (v >>> 1) ^ -(v & 1);
}

export function decodeIndexBuffer(target, count, src) {
  if (count % 3 !== 0) fail(`an index buffer of ${count} indices (not triangles)`);
  if (src.length < 1 + count / 3 + 16) fail("the index data is truncated");
  if ((src[0] & 0xf0) !== 0xe0) fail("not triangle index data (header)");
  const version = src[0] & 0x0f;
  if (version > 1) fail(`index codec version ${version}`);
  const edges = new Int32Array(32).fill(-1);  // 16 edges (a, b)
  const verts = new Int32Array(16).fill(-1);
  let eo = 0;
  let vo = 0;
  let next = 0;
  let last = 0;
  const fecmax = version >= 1 ? 13 : 15;
  let code = 1;
  const state = { pos: 1 + count / 3 };
  const safeEnd = src.length - 16;
  const table = safeEnd;
  const pushEdge = (a, b) => {
    edges[eo * 2] = a;
    edges[eo * 2 + 1] = b;
    eo = (eo + 1) & 15;
  };
  const pushVert = (v, cond = true) => {
    verts[vo] = v;
    if (cond) vo = (vo + 1) & 15;
  };
  for (let i = 0; i < count; i += 3) {
    if (state.pos > safeEnd) fail("the index data is truncated");
    const codetri = src[code++];
    let a;
    let b;
    let c;
    if (codetri < 0xf0) {
      const fe = codetri >> 4;
      const e = (eo - 1 - fe) & 15;
      a = edges[e * 2];
      b = edges[e * 2 + 1];
      const fec = codetri & 15;
      if (fec < fecmax) {
        c = fec === 0 ? next++ : verts[(vo - 1 - fec) & 15];
        pushVert(c, fec === 0);
      } else {
        c = fec !== 15 ? last + (fec - (fec ^ 3)) : last + delta(vbyte(src, state));
        last = c;
        pushVert(c);
      }
      pushEdge(c, b);
      pushEdge(a, c);
    } else {
      let feb;
      let fec;
      if (codetri < 0xfe) {
        const aux = src[table + (codetri & 15)];
        feb = aux >> 4;
        fec = aux & 15;
        a = next++;
        b = feb === 0 ? next++ : verts[(vo - feb) & 15];
        c = fec === 0 ? next++ : verts[(vo - fec) & 15];
        pushVert(a);
        pushVert(b, feb === 0);
        pushVert(c, fec === 0);
      } else {
        const aux = src[state.pos++];
        const fea = codetri === 0xfe ? 0 : 15;
        feb = aux >> 4;
        fec = aux & 15;
        if (aux === 0) next = 0;
        a = fea === 0 ? next++ : 0;
        b = feb === 0 ? next++ : verts[(vo - feb) & 15];
        c = fec === 0 ? next++ : verts[(vo - fec) & 15];
        if (fea === 15) last = a = last + delta(vbyte(src, state));
        if (feb === 15) last = b = last + delta(vbyte(src, state));
        if (fec === 15) last = c = last + delta(vbyte(src, state));
        pushVert(a);
        pushVert(b, feb === 0 || feb === 15);
        pushVert(c, fec === 0 || fec === 15);
      }
      pushEdge(b, a);
      pushEdge(c, b);
      pushEdge(a, c);
    }
    target[i] = a >>> 0;
    target[i + 1] = b >>> 0;
    target[i + 2] = c >>> 0;
  }
  if (state.pos !== safeEnd) fail("the index data has bytes left over");
}

export function decodeIndexSequence(target, count, src) {
  if (src.length < 1 + count + 4) fail("the index data is truncated");
  if ((src[0] & 0xf0) !== 0xd0) fail("not index sequence data (header)");
  const version = src[0] & 0x0f;
  if (version > 1) fail(`index sequence codec version ${version}`);
  const state = { pos: 1 };
  const safeEnd = src.length - 4;
  const last = [0, 0];
  for (let i = 0; i < count; i++) {
    if (state.pos >= safeEnd) fail("the index data is truncated");
    let v = vbyte(src, state);
    const current = v & 1;
    v >>>= 1;
    const index = (last[current] + delta(v)) >>> 0;
    last[current] = index;
    target[i] = index;
  }
  if (state.pos !== safeEnd) fail("the index data has bytes left over");
}

export const MeshoptDecoderJS = {
  supported: true,
  ready: Promise.resolve(),
  decodeVertexBuffer,
  decodeIndexBuffer,
  decodeIndexSequence,
  // GLTFLoader's entry point: `target` is a Uint8Array of count * size bytes.
  decodeGltfBuffer(target, count, size, source, mode, filter) {
    if (filter && filter !== "NONE") fail(`filter ${filter}`);
    if (mode === "ATTRIBUTES") {
      decodeVertexBuffer(target, count, size, source);
      return;
    }
    if (mode !== "TRIANGLES" && mode !== "INDICES") fail(`mode ${mode}`);
    if (size !== 2 && size !== 4) fail(`index size ${size}`);
    const out = new Uint32Array(count);
    if (mode === "TRIANGLES") decodeIndexBuffer(out, count, source);
    else decodeIndexSequence(out, count, source);
    const view = new DataView(target.buffer, target.byteOffset, count * size);
    for (let i = 0; i < count; i++) {
      if (size === 4) view.setUint32(i * 4, out[i], true);
      else view.setUint16(i * 2, out[i], true);
    }
  },
};
