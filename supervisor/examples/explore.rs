use nalgebra::{Matrix4, Vector4};
use plant_emulator::model::{linear, Params, SpringSign, SIN_SECTOR_MIN};
use supervisor::linalg::*;

pub fn main() {
    if std::env::args().nth(1).as_deref() == Some("eig") { eig_main(std::env::args().nth(2).unwrap().parse().unwrap()); return; }
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (q1, q2, q3, q4, r) = (args[0], args[1], args[2], args[3], args[4]);
    let hmode = args.get(5).copied().unwrap_or(0.0);
    let alpha = args.get(6).copied().unwrap_or(0.0);
    let nom = Params { jm: 0.935, jl: 23.303, k: 45.44, b: 1.169, c: 20.196, mgh: 7.76 };
    let boxes: Vec<[[f64; 2]; 3]> = vec![
        [[10.0, 15.0], [nom.k, nom.k], [nom.c, nom.c]],
        [[nom.b, nom.b], [0.25 * nom.k, 0.5 * nom.k], [nom.c, nom.c]],
        [[nom.b, nom.b], [0.5 * nom.k, 0.75 * nom.k], [nom.c, nom.c]],
        [[nom.b, nom.b], [nom.k, nom.k], [30.0, 40.0]],
        [[nom.b, nom.b], [nom.k, nom.k], [nom.c, nom.c]],
    ];
    let verts = |bx: &[[f64; 2]; 3]| {
        let mut v = vec![];
        for b in bx[0] { for k in bx[1] { for c in bx[2] { v.push(Params { b, k, c, ..nom }); } } }
        v
    };
    let center = |bx: &[[f64; 2]; 3]| Params { b: (bx[0][0] + bx[0][1]) / 2.0, k: (bx[1][0] + bx[1][1]) / 2.0, c: (bx[2][0] + bx[2][1]) / 2.0, ..nom };
    let q = Matrix4::from_diagonal(&Vector4::new(q1, q2, q3, q4));
    let mut ks = vec![];
    let mut hs = vec![];
    for bx in &boxes {
        let (a, b) = linear(&center(bx), SpringSign::Physical, 1.0);
        let p = care(&(a + Matrix4::identity() * alpha), &b, &q, r).unwrap();
        let k = b.transpose() * p / r;
        let h = if hmode > 0.0 { lyapunov(&(a - b * k), &Matrix4::identity()).unwrap() } else { p };
        ks.push(k); hs.push(h);
    }
    for i in 0..5 {
        let mut row = vec![];
        for j in 0..5 {
            let mut worst = f64::NEG_INFINITY;
            for v in verts(&boxes[j]) {
                for s in [SIN_SECTOR_MIN, 1.0] {
                    let (a, b) = linear(&v, SpringSign::Physical, s);
                    worst = worst.max(lyapunov_rate(&(a - b * ks[i]), &hs[i]));
                }
            }
            row.push(worst);
        }
        println!("u{} K={:.3?} rates {:?}", i + 1, ks[i].iter().collect::<Vec<_>>(), row.iter().map(|r| format!("{r:8.3}")).collect::<Vec<_>>());
    }
}
