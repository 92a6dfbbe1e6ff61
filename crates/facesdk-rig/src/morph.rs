//! Morph targets of a skin from moved control meshes (paper §2.4 used for animation).
//!
//! An expression is a displacement of the control nodes; the skin follows through the
//! attachment (`Q' = P' + n'_P d`). A morph target is what the skin does: the
//! displacement of every geometry node and the change of its vertex normal, for
//! viewers that blend targets linearly (glTF, three.js, game engines).

use glam::Vec3;
use rayon::prelude::*;

use crate::attach::AttachmentRef;
use crate::deform::deform_into;
use crate::RigError;
use glam::Vec3A;

/// Displacements below this length (in the mesh's units, metres for facesdk) count as
/// none, so the nodes an expression does not reach stay exactly still.
const STILL: f32 = 2e-5;
/// Normal changes with every component under this are none: 0.6 degrees, below what
/// shading shows (and zeros keep a file's sparse targets small).
const NORMAL_STILL: f32 = 0.01;

/// What the morph targets of one skin share.
#[derive(Debug, Clone, Copy)]
pub struct MorphRig<'a> {
    /// The skin's attachment to the control mesh.
    pub attachment: AttachmentRef<'a>,
    /// The control nodes of the neutral face.
    pub control: &'a [Vec3],
    /// The control mesh's triangles.
    pub control_faces: &'a [[u32; 3]],
    /// The skin's triangles, for its vertex normals.
    pub skin_faces: &'a [[u32; 3]],
    /// Skin vertex pairs that shade as one (the UV seam, the closed mouth's cut).
    pub normal_welds: &'a [[u32; 2]],
    /// Skin vertex pairs that are one point of the surface for smoothing (the UV seam;
    /// not the mouth's cut, whose sides move apart).
    pub smooth_welds: &'a [[u32; 2]],
    /// Skin vertex pairs (upper, lower) at one place on the mouth's cut: in a target
    /// that keeps the lips in contact, smoothing never lets the upper one's
    /// displacement along `up` fall below the lower one's (each lip smoothed on its own
    /// would push one edge through the other); where it would, both take their mean
    /// along `up`.
    pub contacts: &'a [[u32; 2]],
    /// The face's up direction, for `contacts`.
    pub up: Vec3,
}

/// Smoothing of each target's displacement over the skin: `iterations` passes of
/// `d ← d + strength (mean of the neighbours' d − d)`.
///
/// The skin follows its control triangles linearly, so where an expression bends the
/// control mesh the displacement's slope jumps along control edges and the shading
/// shows a crease there; a few passes over the much finer skin spread each jump over
/// a few skin triangles, while keeping any displacement that is linear across them
/// (a rotation, a translation) as it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothing {
    /// Passes.
    pub iterations: usize,
    /// Fraction of the way to the neighbours' mean per pass, in (0, 1].
    pub strength: f32,
}

/// One morph target: per skin node, its displacement and the change of its normal.
#[derive(Debug, Clone, PartialEq)]
pub struct MorphTarget {
    /// Position deltas.
    pub positions: Vec<Vec3>,
    /// Normal deltas (moved unit normal minus neutral unit normal).
    pub normals: Vec<Vec3>,
}

/// Compressed lists per vertex: `list[start[i]..start[i + 1]]`.
struct Lists {
    start: Vec<u32>,
    list: Vec<u32>,
}

impl Lists {
    fn of(&self, i: usize) -> &[u32] {
        &self.list[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// The lists of `(owner, item)` pairs, each sorted and without repeats: bucketed by
    /// owner in one counting pass (no sort of all pairs), then each short list sorted.
    fn from_pairs(n: usize, pairs: &[(u32, u32)]) -> Self {
        let mut count = vec![0u32; n + 1];
        for &(p, _) in pairs {
            count[p as usize + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; pairs.len()];
        for &(p, q) in pairs {
            items[fill[p as usize] as usize] = q;
            fill[p as usize] += 1;
        }
        let mut start = vec![0u32; n + 1];
        let mut list = Vec::with_capacity(pairs.len());
        for i in 0..n {
            let own = &mut items[count[i] as usize..count[i + 1] as usize];
            own.sort_unstable();
            let mut last = None;
            for &q in own.iter() {
                if last != Some(q) {
                    list.push(q);
                    last = Some(q);
                }
            }
            start[i + 1] = list.len() as u32;
        }
        Self { start, list }
    }
}

/// The skin's topology the targets share: neighbours, triangles around each vertex,
/// and each vertex's weld partners.
struct Topology {
    neighbours: Lists,
    triangles: Lists,
    partners: Lists,
}

impl Topology {
    fn new(n: usize, faces: &[[u32; 3]], welds: &[[u32; 2]]) -> Self {
        let mut edges = Vec::with_capacity(6 * faces.len());
        let mut around = Vec::with_capacity(3 * faces.len());
        for (t, &[a, b, c]) in faces.iter().enumerate() {
            for (p, q) in [(a, b), (b, c), (c, a)] {
                edges.push((p, q));
                edges.push((q, p));
            }
            for v in [a, b, c] {
                around.push((v, t as u32));
            }
        }
        let mut pairs = Vec::with_capacity(2 * welds.len());
        for &[a, b] in welds {
            pairs.push((a, b));
            pairs.push((b, a));
        }
        Self {
            neighbours: Lists::from_pairs(n, &edges),
            triangles: Lists::from_pairs(n, &around),
            partners: Lists::from_pairs(n, &pairs),
        }
    }
}

/// The vertices within `rings` edges of a nonzero displacement (not through skipped
/// ones): the only ones smoothing can change.
fn active(d: &[Vec3], topo: &Topology, skip: &[bool], rings: usize) -> Vec<u32> {
    let skipped = |i: usize| skip.get(i).copied().unwrap_or(false);
    let mut seen = vec![false; d.len()];
    let mut front: Vec<u32> = (0..d.len() as u32)
        .filter(|&i| d[i as usize] != Vec3::ZERO && !skipped(i as usize))
        .collect();
    for &i in &front {
        seen[i as usize] = true;
    }
    let mut all = front.clone();
    for _ in 0..rings {
        let mut next = Vec::new();
        for &i in &front {
            for &j in topo.neighbours.of(i as usize) {
                if !seen[j as usize] && !skipped(j as usize) {
                    seen[j as usize] = true;
                    next.push(j);
                }
            }
        }
        all.extend_from_slice(&next);
        front = next;
    }
    all
}

/// Per vertex, the fewest smoothing passes after which it can have moved (see
/// [`smooth`]), up to `limit + 1` (farther: not reached in `limit` passes): 0 where the
/// displacement is non-zero, one more per edge from a vertex that smoothing reads (not
/// a skipped one), none across a weld or contact pair.
fn levels(d: &[Vec3], topo: &Topology, skip: &[bool], partners: &Lists, limit: usize) -> Vec<u32> {
    let far = limit as u32 + 1;
    let mut level = vec![far; d.len()];
    let skipped = |i: usize| skip.get(i).copied().unwrap_or(false);
    let mut front: Vec<u32> = (0..d.len() as u32)
        .filter(|&i| d[i as usize] != Vec3::ZERO)
        .collect();
    for k in 0..=limit as u32 {
        // Close the front over the free pairs, at the same level.
        let mut j = 0;
        while j < front.len() {
            let v = front[j] as usize;
            if level[v] > k {
                level[v] = k;
            }
            for &p in partners.of(v) {
                if level[p as usize] > k {
                    level[p as usize] = k;
                    front.push(p);
                }
            }
            j += 1;
        }
        let mut next = Vec::new();
        for &v in &front {
            if skipped(v as usize) {
                continue;
            }
            for &q in topo.neighbours.of(v as usize) {
                if level[q as usize] > k + 1 {
                    level[q as usize] = k + 1;
                    next.push(q);
                }
            }
        }
        front = next;
    }
    level
}

/// Skin vertex pairs that share their values within a smoothing pass: the welds (one
/// point of the surface) and, in a target that keeps the lips in contact, the contact
/// pairs; and the same as each vertex's partners.
struct Shared {
    welds: Vec<[u32; 2]>,
    contacts: Vec<[u32; 2]>,
    partners: Lists,
}

impl Shared {
    fn new(n: usize, welds: &[[u32; 2]], contacts: &[[u32; 2]]) -> Self {
        let mut pairs = Vec::with_capacity(2 * (welds.len() + contacts.len()));
        for &[a, b] in welds.iter().chain(contacts) {
            pairs.push((a, b));
            pairs.push((b, a));
        }
        Self {
            welds: welds.to_vec(),
            contacts: contacts.to_vec(),
            partners: Lists::from_pairs(n, &pairs),
        }
    }
}

fn hold_contact(d: &mut [Vec3], contacts: &[[u32; 2]], up: Vec3) {
    for &[a, b] in contacts {
        let gap = (d[a as usize] - d[b as usize]).dot(up);
        if gap < 0.0 {
            d[a as usize] -= 0.5 * gap * up;
            d[b as usize] += 0.5 * gap * up;
        }
    }
}

fn smooth(d: &mut [Vec3], topo: &Topology, shared: &Shared, skip: &[bool], up: Vec3, s: Smoothing) {
    let mut region = active(d, topo, skip, s.iterations);
    if region.is_empty() {
        return;
    }
    // Pass k can change only the vertices within k + 1 steps of a moving one (a step
    // along an edge from a vertex that is smoothed, or across a weld or contact pair
    // for free, as those share their values within the pass); the rest of the region
    // is still zero with zero neighbours, and stays so. So pass k smooths a prefix of
    // the region ordered by that distance, with the same result as smoothing it all.
    let level = levels(d, topo, skip, &shared.partners, s.iterations);
    region.sort_by_key(|&i| level[i as usize]);
    let reach: Vec<usize> = (0..s.iterations)
        .map(|k| region.partition_point(|&i| level[i as usize] as usize <= k + 1))
        .collect();
    let mut next: Vec<Vec3> = region.iter().map(|&i| d[i as usize]).collect();
    for &upto in &reach {
        pass(
            d,
            topo,
            &region[..upto],
            &mut next,
            skip,
            &shared.welds,
            &shared.contacts,
            up,
            s.strength,
        );
    }
}

/// One smoothing pass over `region` (each vertex toward its neighbours' mean, from the
/// values before the pass; `next` is scratch at least as long), then the welds'
/// averages and the contacts.
#[allow(clippy::too_many_arguments)]
fn pass(
    d: &mut [Vec3],
    topo: &Topology,
    region: &[u32],
    next: &mut [Vec3],
    skip: &[bool],
    welds: &[[u32; 2]],
    contacts: &[[u32; 2]],
    up: Vec3,
    strength: f32,
) {
    let skipped = |i: usize| skip.get(i).copied().unwrap_or(false);
    for (out, &i) in next.iter_mut().zip(region) {
        let own = d[i as usize];
        let mut sum = Vec3::ZERO;
        let mut count = 0u32;
        for &j in topo.neighbours.of(i as usize) {
            if !skipped(j as usize) {
                sum += d[j as usize];
                count += 1;
            }
        }
        *out = if count == 0 {
            own
        } else {
            own + (sum / count as f32 - own) * strength
        };
    }
    for (&i, v) in region.iter().zip(next.iter()) {
        d[i as usize] = *v;
    }
    for &[a, b] in welds {
        let both = 0.5 * (d[a as usize] + d[b as usize]);
        d[a as usize] = both;
        d[b as usize] = both;
    }
    hold_contact(d, contacts, up);
}

/// The normal change of every vertex of a triangle that moved (and of its weld
/// partners); zero elsewhere. Normals as [`facesdk_mesh::vertex_normals`] makes them.
fn normal_deltas(
    posed: &[Vec3],
    delta: &[Vec3],
    faces: &[[u32; 3]],
    topo: &Topology,
    neutral_normals: &[Vec3],
) -> Vec<Vec3> {
    let n = posed.len();
    let mut dirty = vec![false; n];
    let mut list = Vec::new();
    let mark = |v: u32, dirty: &mut Vec<bool>, list: &mut Vec<u32>| {
        if !dirty[v as usize] {
            dirty[v as usize] = true;
            list.push(v);
        }
    };
    for (i, d) in delta.iter().enumerate() {
        if *d != Vec3::ZERO {
            for &t in topo.triangles.of(i) {
                for v in faces[t as usize] {
                    mark(v, &mut dirty, &mut list);
                }
            }
        }
    }
    let mut k = 0;
    while k < list.len() {
        let v = list[k] as usize;
        for &p in topo.partners.of(v) {
            mark(p, &mut dirty, &mut list);
        }
        k += 1;
    }
    let face_normal = |t: u32| {
        let [a, b, c] = faces[t as usize].map(|i| posed[i as usize]);
        (b - a).cross(c - a)
    };
    let own: Vec<Vec3> = list
        .iter()
        .map(|&v| {
            topo.triangles
                .of(v as usize)
                .iter()
                .map(|&t| face_normal(t))
                .sum()
        })
        .collect();
    let mut index = vec![u32::MAX; n];
    for (k, &v) in list.iter().enumerate() {
        index[v as usize] = k as u32;
    }
    let mut out = vec![Vec3::ZERO; n];
    for (k, &v) in list.iter().enumerate() {
        let mut sum = own[k];
        for &p in topo.partners.of(v as usize) {
            sum += own[index[p as usize] as usize];
        }
        let d = sum.normalize_or_zero() - neutral_normals[v as usize];
        if d.abs().max_element() >= NORMAL_STILL {
            out[v as usize] = d;
        }
    }
    out
}

/// What a target's deformation needs to touch only what it moves: a displacement of
/// a few control nodes changes the normals of their neighbours and the skin on the
/// triangles around those, nothing else. The result is the full deformation's (the
/// same sums in the same order), minus the neutral skin.
struct Locality {
    /// The neutral control mesh's welded node normals.
    normals: Vec<Vec3>,
    /// Control triangles around each control node, in increasing order.
    around: Lists,
    /// Skin nodes attached to each control triangle.
    riders: Lists,
    /// Each control node's weld partner, or `u32::MAX`.
    partner: Vec<u32>,
    /// The neutral control nodes and the control triangles.
    control: Vec<Vec3>,
    control_faces: Vec<[u32; 3]>,
    /// Each skin node's barycentric weights and distance on its control triangle.
    weights: Vec<[f32; 3]>,
    distance: Vec<f32>,
}

impl Locality {
    fn new(rig: &MorphRig<'_>) -> Result<Self, RigError> {
        let k = rig.control.len();
        let normals = crate::mesh::control_normals_welded(
            rig.control,
            rig.control_faces,
            rig.attachment.welds,
        )?;
        let mut corner_pairs = Vec::with_capacity(3 * rig.control_faces.len());
        for (t, f) in rig.control_faces.iter().enumerate() {
            for &v in f {
                corner_pairs.push((v, t as u32));
            }
        }
        let riding: Vec<(u32, u32)> = rig
            .attachment
            .triangle
            .iter()
            .enumerate()
            .map(|(node, &t)| (t, node as u32))
            .collect();
        let mut partner = vec![u32::MAX; k];
        for &[a, b] in rig.attachment.welds {
            partner[a as usize] = b;
            partner[b as usize] = a;
        }
        Ok(Self {
            normals,
            around: Lists::from_pairs(k, &corner_pairs),
            riders: Lists::from_pairs(rig.control_faces.len(), &riding),
            partner,
            control: rig.control.to_vec(),
            control_faces: rig.control_faces.to_vec(),
            weights: rig.attachment.weights.to_vec(),
            distance: rig.attachment.distance.to_vec(),
        })
    }

    /// The skin's displacement for the control displacement `d`.
    fn delta(&self, d: &[Vec3], neutral: &[Vec3]) -> Vec<Vec3> {
        let n = neutral.len();
        let mut delta = vec![Vec3::ZERO; n];
        let moved: Vec<u32> = (0..d.len() as u32)
            .filter(|&i| d[i as usize] != Vec3::ZERO)
            .collect();
        if moved.is_empty() {
            return delta;
        }
        let faces = &self.control_faces;
        let position = |i: u32| self.control[i as usize] + d[i as usize];
        // Nodes whose normal changes: the corners of every triangle with a moved corner
        // (and their weld partners, which share the sum).
        let mut touched = vec![false; d.len()];
        let mut renormal = Vec::new();
        let mark = |v: u32, touched: &mut Vec<bool>, list: &mut Vec<u32>| {
            if !touched[v as usize] {
                touched[v as usize] = true;
                list.push(v);
            }
        };
        for &m in &moved {
            for &t in self.around.of(m as usize) {
                for v in faces[t as usize] {
                    mark(v, &mut touched, &mut renormal);
                    let p = self.partner[v as usize];
                    if p != u32::MAX {
                        mark(p, &mut touched, &mut renormal);
                    }
                }
            }
        }
        let face_normal = |t: u32| {
            let [a, b, c] = faces[t as usize].map(position);
            (b - a).cross(c - a).normalize()
        };
        let sum_at = |v: u32| -> Vec3 {
            self.around
                .of(v as usize)
                .iter()
                .fold(Vec3::ZERO, |s, &t| s + face_normal(t))
        };
        let mut new_normal: std::collections::HashMap<u32, Vec3> =
            std::collections::HashMap::with_capacity(renormal.len());
        for &v in &renormal {
            let p = self.partner[v as usize];
            let sum = if p == u32::MAX {
                sum_at(v)
            } else {
                sum_at(v) + sum_at(p)
            };
            new_normal.insert(v, sum.normalize_or_zero());
        }
        let normal = |v: u32| {
            new_normal
                .get(&v)
                .copied()
                .unwrap_or(self.normals[v as usize])
        };
        // Skin on every triangle with a corner whose position or normal changed.
        let mut seen = vec![false; faces.len()];
        for &v in &renormal {
            for &t in self.around.of(v as usize) {
                if std::mem::replace(&mut seen[t as usize], true) {
                    continue;
                }
                let corners = faces[t as usize];
                let pos = corners.map(|c| Vec3A::from(position(c)));
                let nrm = corners.map(|c| Vec3A::from(normal(c)));
                for &q in self.riders.of(t as usize) {
                    let w = self.weights[q as usize];
                    let dist = self.distance[q as usize];
                    let p = pos[0] * w[0] + pos[1] * w[1] + pos[2] * w[2];
                    let nn = nrm[0] * w[0] + nrm[1] * w[1] + nrm[2] * w[2];
                    delta[q as usize] = Vec3::from(p + nn * dist) - neutral[q as usize];
                }
            }
        }
        delta
    }
}

/// What the morph targets of one skin share, prepared once (the neutral skin and its
/// normals, the skin's topology, which skin rides on which control triangle) and
/// owned, so that targets can be made one at a time, on any thread, as their control
/// displacements become known. [`morph_targets`] makes many at once.
pub struct Morpher {
    smoothing: Smoothing,
    up: Vec3,
    skin_faces: Vec<[u32; 3]>,
    neutral: Vec<Vec3>,
    neutral_normals: Vec<Vec3>,
    topo: Topology,
    local: Locality,
    apart: Shared,
    in_contact: Shared,
}

impl Morpher {
    /// Prepares the targets of `rig`'s skin, smoothed by `smoothing`.
    ///
    /// # Errors
    /// [`RigError`] when the attachment does not fit the control mesh, the skin's
    /// triangles or welds name nodes that do not exist, or the smoothing strength is
    /// outside (0, 1].
    pub fn new(rig: &MorphRig<'_>, smoothing: Smoothing) -> Result<Self, RigError> {
        let n = rig.attachment.triangle.len();
        facesdk_mesh::check_triangles(rig.skin_faces, n)?;
        for welds in [rig.normal_welds, rig.smooth_welds, rig.contacts] {
            if let Some((pair, &index)) = welds
                .iter()
                .enumerate()
                .find_map(|(k, w)| w.iter().find(|&&i| i as usize >= n).map(|i| (k, i)))
            {
                return Err(RigError::WeldOutOfRange {
                    pair,
                    index,
                    node_count: n,
                });
            }
        }
        if !(smoothing.strength > 0.0 && smoothing.strength <= 1.0) && smoothing.iterations > 0 {
            return Err(RigError::BadSmoothing {
                strength: smoothing.strength,
            });
        }
        let mut neutral = vec![Vec3::ZERO; n];
        deform_into(
            &rig.attachment,
            rig.control,
            rig.control_faces,
            None,
            &mut neutral,
        )?;
        let neutral_normals =
            facesdk_mesh::vertex_normals(&neutral, rig.skin_faces, rig.normal_welds);
        Ok(Self {
            smoothing,
            up: rig.up,
            skin_faces: rig.skin_faces.to_vec(),
            // One topology for both jobs: smoothing uses the neighbours only, which the
            // welds do not change; the normals use the weld partners too.
            topo: Topology::new(n, rig.skin_faces, rig.normal_welds),
            local: Locality::new(rig)?,
            apart: Shared::new(n, rig.smooth_welds, &[]),
            in_contact: Shared::new(n, rig.smooth_welds, rig.contacts),
            neutral,
            neutral_normals,
        })
    }

    /// Skin nodes.
    #[must_use]
    pub fn skin_nodes(&self) -> usize {
        self.neutral.len()
    }

    /// Control nodes.
    #[must_use]
    pub fn control_nodes(&self) -> usize {
        self.local.control.len()
    }

    /// Whether `displacement` (one per control node) and `skip` (one per skin node,
    /// or none) can make a target.
    ///
    /// # Errors
    /// [`RigError`] when either has the wrong length or a displacement is not finite.
    pub fn check(&self, displacement: &[Vec3], skip: &[bool]) -> Result<(), RigError> {
        if displacement.len() != self.control_nodes() {
            return Err(RigError::LengthMismatch {
                what: "displacement",
                expected: self.control_nodes(),
                actual: displacement.len(),
            });
        }
        if let Some(node) = displacement.iter().position(|v| !v.is_finite()) {
            return Err(RigError::NonFiniteVertex { vertex: node });
        }
        if !skip.is_empty() && skip.len() != self.skin_nodes() {
            return Err(RigError::LengthMismatch {
                what: "skip",
                expected: self.skin_nodes(),
                actual: skip.len(),
            });
        }
        Ok(())
    }

    /// The morph target of the control displacement `displacement`: the skin deformed
    /// by the moved control mesh (§2.4) minus the neutral skin, smoothed (see
    /// [`Smoothing`]) leaving out the skin flagged in `skip` (see [`morph_targets`]),
    /// keeping the lips in contact when `contact`, and the change of its vertex
    /// normals.
    ///
    /// # Errors
    /// As [`Morpher::check`].
    pub fn target(
        &self,
        displacement: &[Vec3],
        skip: &[bool],
        contact: bool,
    ) -> Result<MorphTarget, RigError> {
        self.check(displacement, skip)?;
        let mut delta = self.local.delta(displacement, &self.neutral);
        let still = |delta: &mut [Vec3]| {
            for v in delta.iter_mut() {
                if v.length_squared() < STILL * STILL {
                    *v = Vec3::ZERO;
                }
            }
        };
        still(&mut delta);
        if self.smoothing.iterations > 0 {
            smooth(
                &mut delta,
                &self.topo,
                if contact {
                    &self.in_contact
                } else {
                    &self.apart
                },
                skip,
                self.up,
                self.smoothing,
            );
            still(&mut delta);
        }
        let posed: Vec<Vec3> = self
            .neutral
            .iter()
            .zip(&delta)
            .map(|(a, b)| *a + *b)
            .collect();
        let normals = normal_deltas(
            &posed,
            &delta,
            &self.skin_faces,
            &self.topo,
            &self.neutral_normals,
        );
        Ok(MorphTarget {
            positions: delta,
            normals,
        })
    }
}

/// The morph target of every control displacement in `displacements` (one entry per
/// control node each), computed in parallel by a [`Morpher`].
///
/// `skips`, one per target or none, flags the skin vertices that target's smoothing
/// leaves out, as neither smoothed nor a neighbour: skin that moves by an exact,
/// already smooth motion (a lid turning over its eyeball, whose margin must meet the
/// other lid's) and the skin hidden behind the eyeballs that joins the two lids.
/// `contact`, one per target or none, says which targets keep the lips in contact
/// through the smoothing (see [`MorphRig::contacts`]).
///
/// # Errors
/// [`RigError`] when the attachment does not fit the control mesh, a displacement or a
/// skip has the wrong length or is not finite, the skin's triangles or welds name nodes
/// that do not exist, or the smoothing strength is outside (0, 1].
pub fn morph_targets(
    rig: &MorphRig<'_>,
    displacements: &[&[Vec3]],
    skips: &[&[bool]],
    contact: &[bool],
    smoothing: Smoothing,
) -> Result<Vec<MorphTarget>, RigError> {
    if !contact.is_empty() && contact.len() != displacements.len() {
        return Err(RigError::LengthMismatch {
            what: "contact",
            expected: displacements.len(),
            actual: contact.len(),
        });
    }
    if !skips.is_empty() && skips.len() != displacements.len() {
        return Err(RigError::LengthMismatch {
            what: "skips",
            expected: displacements.len(),
            actual: skips.len(),
        });
    }
    let n = rig.attachment.triangle.len();
    if let Some(bad) = skips.iter().find(|s| s.len() != n) {
        return Err(RigError::LengthMismatch {
            what: "skip",
            expected: n,
            actual: bad.len(),
        });
    }
    let morpher = Morpher::new(rig, smoothing)?;
    for (k, d) in displacements.iter().enumerate() {
        morpher.check(d, skips.get(k).copied().unwrap_or(&[]))?;
    }
    displacements
        .par_iter()
        .enumerate()
        .map(|(k, d)| {
            morpher.target(
                d,
                skips.get(k).copied().unwrap_or(&[]),
                contact.get(k).copied().unwrap_or(false),
            )
        })
        .collect()
}

/// Weighted sums of targets, written into `positions` and `normals` (each
/// `outputs × n` long, `n` the targets' length): output `o` is
/// `Σ_k mix[o · T + k] · targets[k]` (`mix` is `outputs × T`, row-major), in parallel
/// over the outputs. A row that is one weight of 1 copies its target.
///
/// Normal deltas add as positions do: the normal change a viewer shows when it blends
/// the same targets by the same weights.
///
/// # Errors
/// [`RigError::LengthMismatch`] when `mix`, `positions` or `normals` do not fit.
pub fn mix_targets(
    targets: &[MorphTarget],
    mix: &[f32],
    positions: &mut [Vec3],
    normals: &mut [Vec3],
) -> Result<(), RigError> {
    let n = targets.first().map_or(0, |x| x.positions.len());
    if let Some(bad) = targets
        .iter()
        .find(|x| x.positions.len() != n || x.normals.len() != n)
    {
        return Err(RigError::LengthMismatch {
            what: "target",
            expected: n,
            actual: bad.positions.len().min(bad.normals.len()),
        });
    }
    let p: Vec<&[Vec3]> = targets.iter().map(|t| t.positions.as_slice()).collect();
    let nr: Vec<&[Vec3]> = targets.iter().map(|t| t.normals.as_slice()).collect();
    check_mix(targets.len(), n, mix, positions.len(), "positions")?;
    check_mix(targets.len(), n, mix, normals.len(), "normals")?;
    mix_into(&p, n, mix, positions);
    mix_into(&nr, n, mix, normals);
    Ok(())
}

fn check_mix(
    t: usize,
    n: usize,
    mix: &[f32],
    out: usize,
    what: &'static str,
) -> Result<(), RigError> {
    let outputs = mix.len().checked_div(t).unwrap_or(0);
    if t == 0 || mix.len() != outputs * t {
        return Err(RigError::LengthMismatch {
            what: "mix",
            expected: outputs.max(1) * t,
            actual: mix.len(),
        });
    }
    if out != outputs * n {
        return Err(RigError::LengthMismatch {
            what,
            expected: outputs * n,
            actual: out,
        });
    }
    Ok(())
}

/// Weighted sums of equally long rows of vectors (a basis of displacements), written
/// into `out` (`outputs × n` long): output `o` is `Σ_k mix[o · T + k] · rows[k]`
/// (`mix` is `outputs × T`, row-major), in parallel over the outputs. Zero weights
/// cost nothing, and a row that is one weight of 1 copies its source.
///
/// # Errors
/// [`RigError::LengthMismatch`] when the rows differ in length, or `mix` or `out` do
/// not fit.
pub fn mix_rows(rows: &[&[Vec3]], mix: &[f32], out: &mut [Vec3]) -> Result<(), RigError> {
    let n = rows.first().map_or(0, |x| x.len());
    if let Some(bad) = rows.iter().find(|x| x.len() != n) {
        return Err(RigError::LengthMismatch {
            what: "row",
            expected: n,
            actual: bad.len(),
        });
    }
    check_mix(rows.len(), n, mix, out.len(), "out")?;
    mix_into(rows, n, mix, out);
    Ok(())
}

/// [`mix_rows`] once the lengths are known to fit.
fn mix_into(rows: &[&[Vec3]], n: usize, mix: &[f32], out: &mut [Vec3]) {
    if n == 0 {
        return;
    }
    out.par_chunks_mut(n)
        .zip(mix.par_chunks(rows.len()))
        .for_each(|(o, weights)| {
            let terms: Vec<(usize, f32)> = weights
                .iter()
                .enumerate()
                .filter(|(_, &w)| w != 0.0)
                .map(|(k, &w)| (k, w))
                .collect();
            if let [(k, w)] = terms[..] {
                if w == 1.0 {
                    o.copy_from_slice(rows[k]);
                    return;
                }
            }
            o.fill(Vec3::ZERO);
            for &(k, w) in &terms {
                for (a, d) in o.iter_mut().zip(rows[k]) {
                    *a += w * *d;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attach::attach;
    use crate::deform::deform;

    type Mesh = (Vec<Vec3>, Vec<[u32; 3]>);

    /// A unit square control mesh in z = 0 and a finer skin grid just above it.
    fn square() -> (Mesh, Mesh) {
        let control = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        ];
        let cf = vec![[0, 1, 2], [1, 3, 2]];
        let k = 9;
        let mut skin = Vec::new();
        for j in 0..k {
            for i in 0..k {
                skin.push(Vec3::new(i as f32 / 8.0, j as f32 / 8.0, 0.01));
            }
        }
        let mut sf = Vec::new();
        for j in 0..k - 1 {
            for i in 0..k - 1 {
                let a = (j * k + i) as u32;
                sf.push([a, a + 1, a + k as u32]);
                sf.push([a + 1, a + 1 + k as u32, a + k as u32]);
            }
        }
        ((control, cf), (skin, sf))
    }

    #[test]
    fn mixed_targets_are_weighted_sums() {
        let a = MorphTarget {
            positions: vec![Vec3::X, Vec3::Y],
            normals: vec![Vec3::Z, Vec3::ZERO],
        };
        let b = MorphTarget {
            positions: vec![Vec3::Y, Vec3::ZERO],
            normals: vec![Vec3::X, Vec3::X],
        };
        let mix = [1.0, 0.0, 0.5, 2.0, 0.0, 0.0];
        let mut p = vec![Vec3::ONE; 6];
        let mut n = vec![Vec3::ONE; 6];
        mix_targets(&[a, b], &mix, &mut p, &mut n).unwrap();
        assert_eq!(&p[..2], &[Vec3::X, Vec3::Y]);
        assert_eq!(
            &p[2..4],
            &[Vec3::new(0.5, 2.0, 0.0), Vec3::new(0.0, 0.5, 0.0)]
        );
        assert_eq!(
            &n[2..4],
            &[Vec3::new(2.0, 0.0, 0.5), Vec3::new(2.0, 0.0, 0.0)]
        );
        assert_eq!(&p[4..], &[Vec3::ZERO; 2]);
        let t = [MorphTarget {
            positions: vec![Vec3::X],
            normals: vec![Vec3::X],
        }];
        assert!(mix_targets(&t, &[1.0], &mut [Vec3::ZERO; 2], &mut [Vec3::ZERO; 2]).is_err());
    }

    /// Every pass over the whole region, as smoothing is defined.
    fn smooth_everywhere(
        d: &mut [Vec3],
        topo: &Topology,
        welds: &[[u32; 2]],
        skip: &[bool],
        contacts: &[[u32; 2]],
        s: Smoothing,
    ) {
        let region = active(d, topo, skip, s.iterations);
        let mut next = vec![Vec3::ZERO; region.len()];
        for _ in 0..s.iterations {
            pass(
                d,
                topo,
                &region,
                &mut next,
                skip,
                welds,
                contacts,
                Vec3::Y,
                s.strength,
            );
        }
    }

    #[test]
    fn smoothing_pass_by_pass_outward_matches_smoothing_everywhere() {
        // A 30 x 30 grid: a bump in one corner, a weld that carries it far across the
        // grid (as a seam does), a skipped band and a contact pair.
        let k = 30u32;
        let mut faces = Vec::new();
        for j in 0..k - 1 {
            for i in 0..k - 1 {
                let a = j * k + i;
                faces.push([a, a + 1, a + k]);
                faces.push([a + 1, a + 1 + k, a + k]);
            }
        }
        let n = (k * k) as usize;
        let topo = Topology::new(n, &faces, &[]);
        let mut d = vec![Vec3::ZERO; n];
        for j in 0..4 {
            for i in 0..4 {
                d[(j * k + i) as usize] = Vec3::new(0.3 * i as f32, 1.0, -0.2 * j as f32);
            }
        }
        let skip: Vec<bool> = (0..n).map(|v| v % k as usize == 12).collect();
        // The first weld's far end lies in the region, where its neighbours take up the
        // value long before the bump itself would reach them; the second's outside.
        let welds = [[2 * k + 2, 8 * k + 9], [k + 1, 25 * k + 20]];
        let contacts = [[5 * k + 5, 6 * k + 5]];
        for s in [
            Smoothing {
                iterations: 20,
                strength: 0.5,
            },
            Smoothing {
                iterations: 3,
                strength: 1.0,
            },
        ] {
            let mut fast = d.clone();
            let shared = Shared::new(n, &welds, &contacts);
            smooth(&mut fast, &topo, &shared, &skip, Vec3::Y, s);
            let mut plain = d.clone();
            smooth_everywhere(&mut plain, &topo, &welds, &skip, &contacts, s);
            assert_eq!(fast, plain);
            assert!(
                fast[(25 * k + 20) as usize] != Vec3::ZERO,
                "the weld carries it"
            );
            // Two edges from the weld's end, in the region of 20 passes, not of 3.
            assert_eq!(
                fast[(8 * k + 11) as usize] != Vec3::ZERO,
                s.iterations == 20
            );
        }
    }

    #[test]
    fn mixed_rows_are_weighted_sums_and_misfits_are_refused() {
        let a = [Vec3::X, Vec3::Y];
        let b = [Vec3::Z, Vec3::ONE];
        let mut out = vec![Vec3::splat(9.0); 6];
        mix_rows(&[&a, &b], &[0.0, 1.0, 2.0, -1.0, 0.0, 0.0], &mut out).unwrap();
        assert_eq!(&out[..2], &b);
        assert_eq!(
            &out[2..4],
            &[Vec3::new(2.0, 0.0, -1.0), Vec3::new(-1.0, 1.0, -1.0)]
        );
        assert_eq!(&out[4..], &[Vec3::ZERO; 2]);
        assert!(mix_rows(&[&a, &b[..1]], &[1.0, 0.0], &mut out[..2]).is_err());
        assert!(mix_rows(&[&a, &b], &[1.0, 0.0, 1.0], &mut out[..2]).is_err());
        assert!(mix_rows(&[&a, &b], &[1.0, 0.0], &mut out[..3]).is_err());
        assert!(mix_rows(&[], &[], &mut []).is_err());
    }

    #[test]
    fn a_translation_of_the_control_mesh_moves_the_skin_alike() {
        let ((control, cf), (skin, sf)) = square();
        let att = attach(&skin, &control, &cf).unwrap();
        let rig = MorphRig {
            attachment: att.view(),
            control: &control,
            control_faces: &cf,
            skin_faces: &sf,
            normal_welds: &[],
            smooth_welds: &[],
            contacts: &[],
            up: Vec3::Y,
        };
        let shift = vec![Vec3::new(0.0, 0.0, 0.05); 4];
        let lift_one = vec![Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, Vec3::new(0.0, 0.0, 0.2)];
        let none = vec![Vec3::ZERO; 4];
        let smoothing = Smoothing {
            iterations: 3,
            strength: 0.5,
        };
        let out = morph_targets(&rig, &[&shift, &lift_one, &none], &[], &[], smoothing).unwrap();
        assert_eq!(out.len(), 3);
        for d in &out[0].positions {
            assert!((*d - Vec3::new(0.0, 0.0, 0.05)).length() < 1e-5, "{d}");
        }
        assert!(out[0].normals.iter().all(|n| n.length() < 1e-5));
        // Lifting one corner moves that corner's skin most and tilts the normals there.
        let corner = out[1].positions[80].z;
        let origin = out[1].positions[0].z;
        assert!(corner > 0.15 && origin.abs() < 1e-3, "{corner} {origin}");
        assert!(out[1].normals[40].length() > 1e-3);
        assert!(out[2].positions.iter().all(|d| *d == Vec3::ZERO));
        assert!(out[2].normals.iter().all(|d| *d == Vec3::ZERO));
    }

    #[test]
    fn contact_keeps_a_pair_from_crossing_through_the_smoothing() {
        let ((control, cf), (skin, sf)) = square();
        let att = attach(&skin, &control, &cf).unwrap();
        // Vertices 40 and 41 are neighbours; call 40 "upper" and 41 "lower".
        let pair = [[40u32, 41]];
        let rig = MorphRig {
            attachment: att.view(),
            control: &control,
            control_faces: &cf,
            skin_faces: &sf,
            normal_welds: &[],
            smooth_welds: &[],
            contacts: &pair,
            up: Vec3::X,
        };
        // A motion along +x growing with x: 41 (x = 0.625) moves further than 40
        // (x = 0.5), so the push crosses the pair (along `up` = x) and the pull does not.
        let push = vec![
            Vec3::ZERO,
            Vec3::new(0.2, 0.0, 0.0),
            Vec3::ZERO,
            Vec3::new(0.2, 0.0, 0.0),
        ];
        let pull: Vec<Vec3> = push.iter().map(|v| -*v).collect();
        let s = Smoothing {
            iterations: 3,
            strength: 0.5,
        };
        let free = morph_targets(&rig, &[&push, &pull], &[], &[false, false], s).unwrap();
        let held = morph_targets(&rig, &[&push, &pull], &[], &[true, true], s).unwrap();
        let gap = |t: &MorphTarget| (t.positions[40] - t.positions[41]).dot(Vec3::X);
        // Without contact, the push crosses (40's displacement along x below 41's).
        assert!(gap(&free[0]) < -1e-3, "{}", gap(&free[0]));
        assert!(gap(&held[0]) >= -1e-7, "{}", gap(&held[0]));
        // A target that keeps them apart is untouched.
        assert_eq!(free[1].positions, held[1].positions);
        assert!(morph_targets(&rig, &[&push], &[], &[true, true], s).is_err());
    }

    #[test]
    fn the_local_deformation_is_the_full_one() {
        // A 7 x 7 control grid with a bump, and a finer skin grid just above it.
        let k = 7u32;
        let mut control = Vec::new();
        for j in 0..k {
            for i in 0..k {
                let (x, y) = (i as f32 / 6.0, j as f32 / 6.0);
                control.push(Vec3::new(x, y, 0.1 * (3.0 * x).sin() * (2.0 * y).cos()));
            }
        }
        let mut cf = Vec::new();
        for j in 0..k - 1 {
            for i in 0..k - 1 {
                let a = j * k + i;
                cf.push([a, a + 1, a + k]);
                cf.push([a + 1, a + k + 1, a + k]);
            }
        }
        let mut skin = Vec::new();
        for j in 0..25 {
            for i in 0..25 {
                let (x, y) = (0.02 + i as f32 / 26.0, 0.02 + j as f32 / 26.0);
                skin.push(Vec3::new(
                    x,
                    y,
                    0.1 * (3.0 * x).sin() * (2.0 * y).cos() + 0.01,
                ));
            }
        }
        let att = attach(&skin, &control, &cf).unwrap();
        let rig = MorphRig {
            attachment: att.view(),
            control: &control,
            control_faces: &cf,
            skin_faces: &[],
            normal_welds: &[],
            smooth_welds: &[],
            contacts: &[],
            up: Vec3::Y,
        };
        let mut d = vec![Vec3::ZERO; control.len()];
        d[24] = Vec3::new(0.01, -0.02, 0.03);
        d[25] = Vec3::new(0.0, 0.01, 0.02);
        d[10] = Vec3::new(-0.01, 0.0, 0.005);
        let neutral = deform(&att.view(), &control, &cf, Some(1)).unwrap();
        let moved: Vec<Vec3> = control.iter().zip(&d).map(|(c, e)| *c + *e).collect();
        let full = deform(&att.view(), &moved, &cf, Some(1)).unwrap();
        let local = Locality::new(&rig).unwrap().delta(&d, &neutral);
        let mut touched = 0;
        for ((l, f), n) in local.iter().zip(&full).zip(&neutral) {
            assert!((*l - (*f - *n)).length() < 1e-7, "{l} vs {}", *f - *n);
            touched += usize::from(*l != Vec3::ZERO);
        }
        assert!(touched > 0 && touched < skin.len(), "{touched}");
        let none = Locality::new(&rig)
            .unwrap()
            .delta(&[Vec3::ZERO; 49], &neutral);
        assert!(none.iter().all(|v| *v == Vec3::ZERO));
    }

    #[test]
    fn bad_input_is_an_error() {
        let ((control, cf), (skin, sf)) = square();
        let att = attach(&skin, &control, &cf).unwrap();
        let mut rig = MorphRig {
            attachment: att.view(),
            control: &control,
            control_faces: &cf,
            skin_faces: &sf,
            normal_welds: &[],
            smooth_welds: &[],
            contacts: &[],
            up: Vec3::Y,
        };
        let smoothing = Smoothing {
            iterations: 1,
            strength: 0.5,
        };
        let short = vec![Vec3::ZERO; 3];
        assert!(matches!(
            morph_targets(&rig, &[&short], &[], &[], smoothing),
            Err(RigError::LengthMismatch { .. })
        ));
        let bad = Smoothing {
            iterations: 1,
            strength: 1.5,
        };
        assert!(matches!(
            morph_targets(&rig, &[], &[], &[], bad),
            Err(RigError::BadSmoothing { .. })
        ));
        let welds = [[0, 999]];
        rig.normal_welds = &welds;
        assert!(matches!(
            morph_targets(&rig, &[], &[], &[], smoothing),
            Err(RigError::WeldOutOfRange { .. })
        ));
    }
}
