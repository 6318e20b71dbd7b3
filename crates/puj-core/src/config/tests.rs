//! Tests of the configuration as a whole: parsing, merging, and every section's checks reached
//! through `Config::from_toml`.

use super::*;

#[test]
fn minimal_config_gets_defaults() {
    let c = Config::from_toml("[arm]\nsegments = 3\n").unwrap();
    assert_eq!(c.segment_lengths(), vec![0.15; 3]);
    assert_eq!(c.estimation.epsilon_rad, 0.05);
}

#[test]
fn per_segment_lengths() {
    let c = Config::from_toml("[arm]\nsegments = 2\nsegment_length_m = [0.1, 0.2]\n").unwrap();
    assert_eq!(c.segment_lengths(), vec![0.1, 0.2]);
    let e = Config::from_toml("[arm]\nsegments = 3\nsegment_length_m = [0.1, 0.2]\n");
    assert!(e.unwrap_err().to_string().contains("arm.segment_length_m"));
}

#[test]
fn unknown_keys_are_named() {
    let e = Config::from_toml("[arm]\nsegments = 3\nsegmnets = 4\n").unwrap_err();
    assert!(e.to_string().contains("segmnets"), "{e}");
    let e = Config::from_toml("[arm]\nsegments = 3\n[estimaton]\n").unwrap_err();
    assert!(e.to_string().contains("estimaton"), "{e}");
}

#[test]
fn wrong_types_are_named() {
    let e = Config::from_toml("[arm]\nsegments = \"four\"\n").unwrap_err();
    assert!(e.to_string().contains("segments"), "{e}");
    let e = Config::from_toml("[arm]\nsegments = 4\nparametrization = \"pcc\"\n").unwrap_err();
    assert!(e.to_string().contains("parametrization"), "{e}");
}

#[test]
fn bounds_are_named() {
    let e = Config::from_toml("[arm]\nsegments = 0\n").unwrap_err();
    assert!(e.to_string().contains("arm.segments = 0"), "{e}");
    let e = Config::from_toml("[arm]\nsegments = 2\nsegment_length_m = [0.1, -1]\n").unwrap_err();
    assert!(
        e.to_string().contains("arm.segment_length_m[1] = -1"),
        "{e}"
    );
}

#[test]
fn shipped_paper_arm_parses() {
    let c = Config::from_toml(PAPER_ARM_TOML).unwrap();
    assert_eq!(c, Config::paper_arm());
    assert_eq!(c.segment_lengths(), vec![0.15; 4]);
}

#[test]
fn merged_overrides_only_the_given_keys() {
    let c = Config::paper_arm();
    let m = c.merged("[estimation]\nepsilon_rad = 0.01\n").unwrap();
    assert_eq!(m.estimation.epsilon_rad, 0.01);
    assert_eq!(m.estimation.method, c.estimation.method);
    assert_eq!(m.material, c.material);
    let e = c.merged("[estimation]\nepsilonrad = 0.01\n").unwrap_err();
    assert!(e.to_string().contains("epsilonrad"), "{e}");
}

#[test]
fn round_trips_through_toml() {
    let c = Config::with_segments(4, Parametrization::TorsionFree).unwrap();
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
}

/// `fragment` laid over a valid four-segment arm is refused by `Config::from_toml`, with a
/// message containing `key`.
fn refused(fragment: &str, key: &str) {
    let text = format!("[arm]\nsegments = 4\n{fragment}\n");
    match Config::from_toml(&text) {
        Ok(_) => panic!("accepted: {fragment:?}"),
        Err(e) => assert!(e.to_string().contains(key), "{fragment:?}: {e}"),
    }
}

/// One bad value per optional section, refused through `Config::from_toml`: (section, TOML
/// fragment, what the message must contain).
const BAD_VALUE_PER_SECTION: [(&str, &str, &str); 8] = [
    (
        "estimation",
        "[estimation]\nepsilon_rad = 2",
        "estimation.epsilon_rad = 2",
    ),
    (
        "material",
        "[material]\npoisson_ratio = 0.7",
        "material.poisson_ratio = 0.7",
    ),
    (
        "actuation",
        "[actuation]\nchamber_area_m2 = 0",
        "actuation.chamber_area_m2 = 0",
    ),
    (
        "sim",
        "[sim]\nelements_per_segment = 0",
        "sim.elements_per_segment = 0",
    ),
    ("controller", "[controller]\nkp = -1", "controller.kp = -1"),
    ("safety", "[safety]\nhold_s = -1", "safety.hold_s = -1"),
    (
        "mocap",
        "[mocap]\nbodies = [0, 1, 2]",
        "mocap.bodies has 3 entries",
    ),
    ("valves", "[valves]\ntimeout_s = 0", "valves.timeout_s = 0"),
];

/// Every section's validation is reached from `Config`: each optional section has a bad value
/// above, and each is refused. A section whose check `Config::validate` lost fails here.
#[test]
fn every_section_is_validated_from_config() {
    let covered: Vec<&str> = BAD_VALUE_PER_SECTION.iter().map(|(s, _, _)| *s).collect();
    assert_eq!(
        covered,
        Config::SECTIONS,
        "one bad value per section, in order"
    );
    for (_, fragment, key) in BAD_VALUE_PER_SECTION {
        refused(fragment, key);
    }
    // The shipped configurations pass every section.
    for text in [
        PAPER_ARM_TOML,
        include_str!("../../../../configs/emulated.toml"),
    ] {
        Config::from_toml(text).unwrap();
    }
}

#[test]
fn estimation_refuses_bad_values() {
    refused("[estimation]\nepsilon_rad = 2", "estimation.epsilon_rad");
    refused(
        "[estimation]\nposition_noise_m = nan",
        "estimation.position_noise_m",
    );
}

#[test]
fn material_refuses_bad_values() {
    refused("[material]\npoisson_ratio = 0.7", "material.poisson_ratio");
    refused(
        "[material]\nyoungs_modulus_pa = 0",
        "material.youngs_modulus_pa",
    );
}

#[test]
fn actuation_refuses_bad_values() {
    refused(
        "[actuation]\nchamber_area_m2 = 0",
        "actuation.chamber_area_m2",
    );
    refused(
        "[actuation]\nmax_pressure_pa = 1e9",
        "actuation.max_pressure_pa = 1000000000 must be in (0, 1e6] Pa",
    );
    refused(
        "[actuation]\nmax_pressure_pa = 0",
        "actuation.max_pressure_pa = 0",
    );
}

#[test]
fn sim_refuses_bad_values() {
    refused(
        "[sim]\nelements_per_segment = 0",
        "sim.elements_per_segment",
    );
    refused("[sim]\ngravity_m_s2 = [0, 0, inf]", "sim.gravity_m_s2[2]");
}

#[test]
fn controller_refuses_bad_values() {
    refused("[controller]\nkp = -1", "controller.kp");
    refused("[controller]\nrate_hz = nan", "controller.rate_hz");
    refused(
        "[controller]\nload_estimation_s = -1",
        "controller.load_estimation_s = -1",
    );
    refused(
        "[controller]\nload_estimation_s = inf",
        "controller.load_estimation_s",
    );
    refused(
        "[controller]\nfeedforward_notch_hz = -1",
        "controller.feedforward_notch_hz = -1",
    );
    // At 20 Hz the mode must lie below 10 Hz, where the bilinear map still reaches it.
    refused(
        "[controller]\nrate_hz = 20\nfeedforward_notch_hz = 10",
        "controller.feedforward_notch_hz = 10 must be 0 (off) or a frequency below half of \
         controller.rate_hz",
    );
    refused(
        "[controller]\nfeedforward_notch_width = 0",
        "controller.feedforward_notch_width = 0",
    );
    refused(
        "[controller]\nfeedforward_notch_width = nan",
        "controller.feedforward_notch_width",
    );
}

/// `controller.bending_coupling`: n rows of n values, symmetric, zero diagonal, and each
/// bending plane's `diag(k_θ) + C` positive definite; each refusal names the entry.
#[test]
fn bending_coupling_refuses_bad_values() {
    let ok =
        "[0.0, 5.0, 1.0, 0.2], [5.0, 0.0, 1.0, 0.2], [1.0, 1.0, 0.0, 0.2], [0.2, 0.2, 0.2, 0.0]";
    let c = Config::from_toml(&format!(
        "[arm]\nsegments = 4\n[controller]\nbending_coupling = [{ok}]\n"
    ))
    .unwrap();
    assert_eq!(c.controller.bending_coupling[0][1], 5.0);
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    let bad = |m: &str, key: &str| refused(&format!("[controller]\nbending_coupling = [{m}]"), key);
    bad("[0.0, 1.0], [1.0, 0.0]", "2 rows but arm.segments = 4");
    bad(
        &ok.replace("[0.2, 0.2, 0.2, 0.0]", "[0.2, 0.2, 0.0]"),
        "bending_coupling[3] has 3 values",
    );
    bad(
        &ok.replacen("[0.0, 5.0", "[1.0, 5.0", 1),
        "bending_coupling[0][0] = 1 must be 0",
    );
    bad(
        &ok.replacen("[5.0, 0.0", "[4.0, 0.0", 1),
        "bending_coupling[0][1] = 5 but",
    );
    bad(&ok.replacen("0.2]", "nan]", 1), "bending_coupling[0][3]");
    // Against the default k_θ = 55.6 N·m/rad, a coupling of 60 leaves a bend that takes none.
    bad(&ok.replace("5.0", "60.0"), "not positive definite");
}

#[test]
fn safety_refuses_bad_values() {
    refused("[safety]\nhold_s = -1", "safety.hold_s");
    refused(
        "[safety]\nmax_pressure_pa = 1e7",
        "safety.max_pressure_pa = 10000000 must be in (0, 1e6] Pa",
    );
    refused(
        "[safety]\nmax_pressure_pa = 3e5",
        "safety.max_pressure_pa = 300000 must be in (0, actuation.max_pressure_pa = 250000]",
    );
}

#[test]
fn mocap_refuses_bad_values() {
    refused("[mocap]\nbodies = [0, 1, 2]", "mocap.bodies has 3 entries");
    refused("[mocap]\nstale_after_s = 0", "mocap.stale_after_s");
    for v in ["-1", "nan", "inf", "1e9"] {
        refused(
            &format!("[mocap]\nstale_after_s = {v}"),
            "mocap.stale_after_s",
        );
    }
}

/// `[valves]` is checked by `Config`: a channel used twice or out of range, a timeout that is
/// not a finite number > 0, and an absurd pressure limit are refused with the key named.
#[test]
fn valves_refuses_bad_values() {
    refused(
        "[valves]\nchannels = [[0,1,2,3],[4,5,6,7],[8,9,10,11],[12,13,14,14]]",
        "valves.channels[3][3] = 14 is already used by valves.channels[3][2]",
    );
    refused(
        "[valves]\nchannels = [[0,1,2,3],[4,5,6,7],[8,9,10,11],[12,13,14,99]]",
        "valves.channels[3][3] = 99 must be < the backend's 16 channels",
    );
    for v in ["0", "-1", "nan", "inf"] {
        refused(&format!("[valves]\ntimeout_s = {v}"), "valves.timeout_s");
        refused(
            &format!("[valves]\nconnect_timeout_s = {v}"),
            "valves.connect_timeout_s",
        );
    }
    refused(
        "[valves]\nmax_pressure_pa = 1e7",
        "valves.max_pressure_pa = 10000000 must be in (0, 1e6] Pa",
    );
    refused(
        "[valves]\n[valves.serial]\nvent_timeout_s = 0.01",
        "valves.serial.vent_timeout_s",
    );
}

/// The hard cap is the smallest limit any section declares.
#[test]
fn pressure_cap_is_the_smallest_declared_limit() {
    let c = Config::from_toml("[arm]\nsegments = 4\n[actuation]\nmax_pressure_pa = 3e5\n[safety]\nmax_pressure_pa = 2.5e5\n").unwrap();
    assert_eq!(c.pressure_cap_pa(), 2.5e5);
    let c = c.merged("[valves]\nmax_pressure_pa = 2e5").unwrap();
    assert_eq!(c.pressure_cap_pa(), 2.0e5);
    let c = c.merged("[valves]\nmax_pressure_pa = 9e5").unwrap();
    assert_eq!(c.pressure_cap_pa(), 2.5e5);
    let c = Config::from_toml("[arm]\nsegments = 4\n[actuation]\nmax_pressure_pa = 3e5\n").unwrap();
    assert_eq!(c.pressure_cap_pa(), 3.0e5);
}
