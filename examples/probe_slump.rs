use std::time::Instant;
use viscomelt::Simulation;
use viscomelt::scene::{SceneSource, from_toml_str};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let pressure = args.get(1).cloned().unwrap_or("dfsph".into());
    let jump: f64 = args.get(2).map_or(1e4, |s| s.parse().unwrap());
    let across: f64 = args.get(3).map_or(18.0, |s| s.parse().unwrap());
    let extra = args.get(4).cloned().unwrap_or_default().replace(';', "\n");
    let height = 0.05f64;
    let friction: f64 = std::env::var("FRICTION").ok().and_then(|v| v.parse().ok()).unwrap_or(0.5);
    let yield_stress: f64 = std::env::var("TAU0").ok().and_then(|v| v.parse().ok()).unwrap_or(50.0);
    let spacing = height / across;
    let text = format!(r#"
[scene]
particle_spacing = {spacing}
fps = 24
frames = 49
[solver]
pressure = "{pressure}"
{extra}
[[material]]
name = "paste"
density = 1000.0
yield_stress = {yield_stress}
consistency = 1.0
power_index = 1.0
jump_solid = {jump}
jump_liquid = {jump}
[[object]]
name = "cylinder"
material = "paste"
primitive = {{ cylinder = {{ base = [0.0, 0.0, 0.0], axis = "Z", radius = 0.025, height = 0.05 }} }}
[[collider]]
ground = {{ height = 0.0 }}
friction = {friction}
"#);
    let scene = from_toml_str(&text, SceneSource::default()).unwrap();
    let mut sim = Simulation::new(&scene).unwrap();
    let start = Instant::now();
    let mut last_h = 0.0;
    while !sim.finished() {
        let stats = sim.advance_frame().unwrap().clone();
        let p = sim.particles();
        let mut zs: Vec<f32> = (0..p.len()).filter(|&i| { let x = p.position[i]; (x.x*x.x + x.y*x.y).sqrt() < (height as f32)/4.0 }).map(|i| p.position[i].z).collect();
        zs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let h = zs[((zs.len() as f64 * 0.98) as usize).min(zs.len()-1)] as f64;
        let s = (height - h) / height;
        let f = stats.frame;
        let rates: Vec<f32> = sim.viscosity().to_vec();
        let mut eta = rates.clone(); eta.sort_by(|a,b| a.partial_cmp(b).unwrap());
        if f <= 8 || f % 6 == 1 || f == 49 {
            println!("frame {f} t {:.3} slump {s:.4} dh {:.2e} KE {:.3e} vmax {:.3e} steps {} piters {} div {} cg {} derr {:.1e}/{:.1e} eta_med {:.3e} eta_p10 {:.3e} wall {:.1}",
                stats.time, (h-last_h)/spacing, stats.kinetic_energy, stats.max_speed, stats.substeps, stats.pressure_iterations, stats.divergence_iterations, stats.cg_iterations, stats.density_error_mean, stats.density_error_max,
                eta[eta.len()/2], eta[eta.len()/10], start.elapsed().as_secs_f64());
        }
        last_h = h;
        if std::env::var("DIAG").is_ok() && f >= 20 && f % 2 == 0 {
            let eta = sim.viscosity();
            let mut idx: Vec<usize> = (0..p.len()).collect();
            idx.sort_by(|&a, &b| p.velocity[b].length().partial_cmp(&p.velocity[a].length()).unwrap());
            for &i in idx.iter().take(4) {
                let x = p.position[i];
                print!(" [r {:.4} z {:.4} v {:.1e} vz {:.1e} eta {:.1e} rho {:.0}]", (x.x*x.x+x.y*x.y).sqrt(), x.z, p.velocity[i].length(), p.velocity[i].z, eta[i], sim.density()[i]);
            }
            println!(" f{f}");
        }
        if std::env::var("PROFILE").is_ok() && (f == 13 || f == 25) {
            let eta = sim.viscosity();
            for layer in 0..8 {
                let (lo, hi) = (layer as f32 * 2.0 * spacing as f32, (layer as f32 + 1.0) * 2.0 * spacing as f32);
                for ring in 0..4 {
                    let (r0, r1) = (ring as f32 * 0.015, (ring as f32 + 1.0) * 0.015);
                    let idx: Vec<usize> = (0..p.len()).filter(|&i| { let x = p.position[i]; let r = (x.x*x.x+x.y*x.y).sqrt(); x.z >= lo && x.z < hi && r >= r0 && r < r1 }).collect();
                    if idx.is_empty() { print!("            .            "); continue; }
                    let me = idx.iter().map(|&i| eta[i].ln()).sum::<f32>() / idx.len() as f32;
                    let mv = idx.iter().map(|&i| p.velocity[i].length()).sum::<f32>() / idx.len() as f32;
                    print!(" {:5} eta {:8.1e} v {:7.1e} |", idx.len(), me.exp(), mv);
                }
                println!(" z<{hi:.4}");
            }
        }
    }
}
