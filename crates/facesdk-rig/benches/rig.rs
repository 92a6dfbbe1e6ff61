//! Attach and deform 100k geometry nodes on a bumpy 642-node control sphere.
//!
//! `cargo bench -p facesdk-rig`; the Python side (`make bench`) runs the same sizes
//! against a numpy implementation and prints the ratios.

// A benchmark may stop on a broken fixture.
#![allow(clippy::expect_used)]

use std::collections::HashMap;

use criterion::{criterion_group, criterion_main, Criterion};
use facesdk_rig::{attach, deform};
use glam::Vec3;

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
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let (ab, bc, ca) = (
                midpoint(a, b, &mut v),
                midpoint(b, c, &mut v),
                midpoint(c, a, &mut v),
            );
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

fn bumpy(p: Vec3) -> Vec3 {
    p * 0.1 * (1.0 + 0.08 * (3.0 * p.x).sin() * (2.0 * p.y).cos())
}

fn bench(c: &mut Criterion) {
    let (control, faces) = icosphere(3);
    let control: Vec<Vec3> = control.into_iter().map(bumpy).collect();
    let (fine, _) = icosphere(7);
    let geometry: Vec<Vec3> = fine
        .iter()
        .take(100_000)
        .enumerate()
        .map(|(i, p)| bumpy(*p) * (1.0 + 0.03 * ((i as f32 * 0.618).fract() * 2.0 - 1.0)))
        .collect();
    let att = attach(&geometry, &control, &faces).expect("attach");
    let moved: Vec<Vec3> = control.iter().map(|p| *p * 1.01).collect();
    let mut group = c.benchmark_group("rig_100k");
    group.sample_size(10);
    group.bench_function("attach", |b| b.iter(|| attach(&geometry, &control, &faces)));
    group.bench_function("deform_1_thread", |b| {
        b.iter(|| deform(&att.view(), &moved, &faces, Some(1)))
    });
    group.bench_function("deform_all_threads", |b| {
        b.iter(|| deform(&att.view(), &moved, &faces, None))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
