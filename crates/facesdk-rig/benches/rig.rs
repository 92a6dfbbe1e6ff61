//! Attach and deform 100k geometry nodes on a bumpy 642-node control sphere.
//!
//! `cargo bench -p facesdk-rig`; the Python side (`make bench`) runs the same sizes
//! against a numpy implementation and prints the ratios.

// A benchmark may stop on a broken fixture.
#![allow(clippy::expect_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use common::icosphere;
use criterion::{criterion_group, criterion_main, Criterion};
use facesdk_rig::{attach, deform};
use glam::Vec3;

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
