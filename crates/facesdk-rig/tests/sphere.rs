//! Attachment and deformation on sphere meshes: a fine geometry mesh over a coarse
//! control mesh, the configuration of the generic head.

use std::collections::HashMap;

use facesdk_rig::{attach, control_normals, deform};
use glam::Vec3;

/// An icosphere of radius 1: `levels` subdivisions of the icosahedron.
fn icosphere(levels: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut v: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vec3::from_array(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(f.len() * 4);
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vec3>| -> u32 {
            let key = (a.min(b), a.max(b));
            *mid.entry(key).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

fn lcg(seed: &mut u64) -> f32 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

#[test]
fn unmoved_control_mesh_reproduces_every_node() {
    let (control, faces) = icosphere(2);
    let (fine, _) = icosphere(4);
    let mut seed = 1;
    // Nodes on both sides of the control surface, at varying depths.
    let geometry: Vec<Vec3> = fine
        .iter()
        .map(|p| *p * (1.0 + 0.05 * lcg(&mut seed)))
        .collect();
    let att = attach(&geometry, &control, &faces).unwrap();
    assert_eq!(att.fallback_count(), 0);
    for w in &att.weights {
        assert!(w.iter().all(|x| (0.0..=1.0).contains(x)), "{w:?}");
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
    let back = deform(&att.view(), &control, &faces, None).unwrap();
    let worst = geometry
        .iter()
        .zip(&back)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f32::max);
    assert!(
        worst < 1e-5,
        "worst reproduction error {worst} (head size 2)"
    );
    let serial = deform(&att.view(), &control, &faces, Some(1)).unwrap();
    assert_eq!(serial, back);
}

#[test]
fn each_node_takes_the_smallest_distance() {
    let (control, faces) = icosphere(1);
    let normals = control_normals(&control, &faces).unwrap();
    let (fine, _) = icosphere(3);
    let geometry: Vec<Vec3> = fine.iter().map(|p| *p * 1.02).collect();
    let att = attach(&geometry, &control, &faces).unwrap();
    for (i, q) in geometry.iter().enumerate() {
        let [a, b, c] = faces[att.triangle[i] as usize].map(|k| k as usize);
        let w = att.weights[i];
        let p = control[a] * w[0] + control[b] * w[1] + control[c] * w[2];
        let n = normals[a] * w[0] + normals[b] * w[1] + normals[c] * w[2];
        // Q − P is parallel to n_P ...
        assert!((*q - p).cross(n).length() < 1e-5);
        // ... and d is the distance along it, small here: the node is just outside.
        assert!(
            att.distance[i] > 0.0 && att.distance[i] < 0.1,
            "{}",
            att.distance[i]
        );
    }
}

#[test]
fn moving_a_control_node_moves_its_neighbourhood_only() {
    let (control, faces) = icosphere(2);
    let (fine, _) = icosphere(4);
    let geometry: Vec<Vec3> = fine.iter().map(|p| *p * 1.01).collect();
    let att = attach(&geometry, &control, &faces).unwrap();
    let mut moved = control.clone();
    moved[0] *= 1.1;
    let out = deform(&att.view(), &moved, &faces, None).unwrap();
    let touched = |tri: u32| faces[tri as usize].contains(&0);
    for (i, (a, b)) in geometry.iter().zip(&out).enumerate() {
        let shift = (*a - *b).length();
        let ring = faces[att.triangle[i] as usize]
            .iter()
            .any(|&k| faces.iter().any(|f| f.contains(&0) && f.contains(&k)));
        if !ring {
            // Neither the triangle nor the normals of its corners changed.
            assert!(shift < 1e-6, "node {i} moved {shift}");
        }
        if touched(att.triangle[i])
            && att.weights[i][faces[att.triangle[i] as usize]
                .iter()
                .position(|&k| k == 0)
                .unwrap()]
                > 0.5
        {
            assert!(
                shift > 0.03,
                "node {i} near the moved node moved only {shift}"
            );
        }
    }
}
