//! Checkpoints resume bit for bit: for each scene below, a simulation restored from a checkpoint taken at
//! a frame boundary and advanced further must hold exactly the state (every field a checkpoint carries,
//! compared as its bytes) and report exactly the last frame's statistics (energies, heat balance, solver
//! counts; not wall times) of the simulation that never stopped. The scenes cover the solver paths whose
//! carried state differs: DFSPH after an impact (the divergence solve's previous dt), the rigid limit with
//! implicit viscosity (its warm start), a melt of two Newtonian materials (the viscosity set once at setup
//! and only reordered since), heat sources (the per-particle source power sampled at the start positions),
//! WCSPH with explicit heat, and held particles. Each runs past step 64, where the particles are
//! reordered along the Morton curve. `tests/python/test_resume.py` does the same end to end with the CLI,
//! a SIGKILL and every output file.

mod common;

use viscomelt::sim::checkpoint::SceneIdentity;

const BLOCK: &str = r#"
[scene]
particle_spacing = 0.01
fps = 24
frames = FRAMES
[solver]
SOLVER
[[material]]
name = "wax"
preset = "paraffin_wax"
MATERIAL
[[object]]
name = "block"
material = "wax"
primitive = { box = { min = [0.0, 0.0, LIFT], max = [0.05, 0.05, TOP] } }
temperature = TEMPERATURE
[[collider]]
ground = { height = 0.0 }
friction = 0.5
EXTRA
"#;

struct Case {
    name: &'static str,
    frames: u32,
    solver: &'static str,
    material: &'static str,
    lift: f64,
    temperature: &'static str,
    extra: &'static str,
    hold_bottom: bool,
}

impl Case {
    fn text(&self) -> String {
        BLOCK
            .replace("FRAMES", &self.frames.to_string())
            .replace("SOLVER", self.solver)
            .replace("MATERIAL", self.material)
            .replace("LIFT", &self.lift.to_string())
            .replace("TOP", &(self.lift + 0.06).to_string())
            .replace("TEMPERATURE", self.temperature)
            .replace("EXTRA", self.extra)
    }
}

fn simulation(case: &Case) -> viscomelt::Simulation {
    let mut sim = common::simulation(&case.text());
    if case.hold_bottom {
        let held = sim.particles().position.iter().map(|x| x.z < case.lift as f32 + 0.015).collect();
        sim.hold(held).unwrap();
    }
    sim
}

/// Runs `case` to its end once straight through and once from a checkpoint at every frame in `at`;
/// every end state must be the straight run's, byte for byte.
fn resumes_exactly(case: &Case, at: &[u32]) {
    let scene = common::scene(&case.text());
    let identity = SceneIdentity::of(&scene);
    let mut straight = simulation(case);
    let setup = straight.setup_fingerprint();
    let mut checkpoints = Vec::new();
    while !straight.finished() {
        straight.advance_frame().unwrap();
        if at.contains(&straight.clock().frame) {
            checkpoints.push(straight.encode_checkpoint(&identity, setup));
        }
    }
    assert!(straight.clock().steps > 64, "{}: {} steps do not reach the first reordering", case.name, straight.clock().steps);
    let expected = straight.encode_checkpoint(&identity, setup);
    let expected_stats = stats_without_wall_times(straight.frame_stats());
    for (bytes, &frame) in checkpoints.iter().zip(at) {
        let mut resumed = simulation(case);
        let path = std::path::Path::new("test.ckpt");
        assert_eq!(resumed.restore_checkpoint(bytes, path, &identity).unwrap(), frame);
        while !resumed.finished() {
            resumed.advance_frame().unwrap();
        }
        assert!(resumed.encode_checkpoint(&identity, setup) == expected, "{}: resumed after frame {frame}, the end state differs", case.name);
        assert_eq!(stats_without_wall_times(resumed.frame_stats()), expected_stats, "{}: resumed after frame {frame}, the last frame's statistics differ", case.name);
    }
}

/// A frame's statistics (energies, the heat balance, solver counts) without the wall times.
fn stats_without_wall_times(stats: &viscomelt::sim::FrameStats) -> serde_json::Value {
    let mut value = serde_json::to_value(stats).unwrap();
    let table = value.as_object_mut().unwrap();
    table.remove("wall_seconds");
    table.remove("stages");
    value
}

#[test]
fn a_dropped_block_resumes_exactly_through_its_impact() {
    let case = Case {
        name: "dropped molten block (DFSPH impact)",
        frames: 10,
        solver: "",
        material: "",
        lift: 0.03,
        temperature: "{ uniform = 80.0 }",
        extra: "",
        hold_bottom: false,
    };
    resumes_exactly(&case, &[2, 3, 4, 5, 6, 8]);
}

#[test]
fn a_half_frozen_block_resumes_exactly() {
    let case = Case {
        name: "rigid bottom, implicit viscosity top",
        frames: 10,
        solver: r#"viscosity = "implicit""#,
        material: "",
        lift: 0.0,
        temperature: r#"{ gradient = { axis = "Z", from = 20.0, to = 80.0 } }"#,
        extra: "[thermal]\nambient = 20.0\nsurface_transfer = 10.0\ntime_scale = 20.0",
        hold_bottom: false,
    };
    resumes_exactly(&case, &[3, 7]);
}

#[test]
fn a_newtonian_melt_with_heat_sources_resumes_exactly() {
    let case = Case {
        name: "two Newtonian materials, heat lamp, held bottom",
        frames: 10,
        solver: "",
        material: "yield_stress = 0.0\nconsistency = 5.0",
        lift: 0.0,
        temperature: r#"{ gradient = { axis = "X", from = 40.0, to = 70.0 } }"#,
        extra: concat!(
            "[thermal]\nambient = 20.0\nsurface_transfer = 10.0\ntime_scale = 50.0\n",
            "[[thermal.source]]\nregion = { box = { min = [0.0, 0.0, 0.03], max = [0.05, 0.05, 0.06] } }\npower_density = 2e6\n",
            // A second, denser and more viscous Newtonian material beside the first: masses, rest densities
            // and viscosities differ per particle.
            "[[material]]\nname = \"syrup\"\npreset = \"paraffin_wax\"\nyield_stress = 0.0\nconsistency = 50.0\ndensity = 1100.0\n",
            "[[object]]\nname = \"drop\"\nmaterial = \"syrup\"\nprimitive = { box = { min = [0.06, 0.0, 0.0], max = [0.09, 0.05, 0.04] } }\ntemperature = { uniform = 60.0 }\n",
        ),
        hold_bottom: true,
    };
    resumes_exactly(&case, &[3, 7]);
}

#[test]
fn a_wcsph_melt_resumes_exactly() {
    let case = Case {
        name: "WCSPH, explicit heat",
        frames: 3,
        solver: "pressure = \"wcsph\"\nheat = \"explicit\"",
        material: "",
        lift: 0.0,
        temperature: "{ uniform = 75.0 }",
        extra: "[thermal]\nambient = 20.0\nsurface_transfer = 50.0",
        hold_bottom: false,
    };
    resumes_exactly(&case, &[2]);
}
