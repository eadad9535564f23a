//! The fuzz targets' seed corpus (fuzz/corpus/<target>/) replayed through the same
//! checks as `cargo fuzz` runs, so the ordinary test suite proves the corpus never
//! crashes a decoder.

use socioform_tests::workspace;

#[test]
fn every_seed_of_every_fuzz_target_replays_without_a_crash() {
    let corpus = workspace().join("fuzz/corpus");
    let mut replayed = 0;
    for target in socioform_wire::fuzz::TARGETS
        .iter()
        .copied()
        .chain(["scenario_toml"])
    {
        let dir = corpus.join(target);
        let entries = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("no seed corpus at {}: {e}", dir.display()));
        let (mut n, mut accepted) = (0, 0);
        for entry in entries {
            let path = entry.expect("corpus entry").path();
            let bytes = std::fs::read(&path).expect("seed");
            let ok = if target == "scenario_toml" {
                std::str::from_utf8(&bytes).is_ok_and(|text| {
                    socioform_core::scenario::Scenario::from_toml_str(text, "seed.toml").is_ok()
                })
            } else {
                socioform_wire::fuzz::check_target(target, &bytes)
                    .unwrap_or_else(|| panic!("no check for {target}"))
            };
            n += 1;
            accepted += usize::from(ok);
        }
        // The seeds lead the fuzzer down both roads: accepted and refused.
        assert!(
            accepted > 0 && accepted < n,
            "{}: {accepted} of {n} seeds accepted",
            dir.display()
        );
        replayed += n;
    }
    println!("replayed {replayed} seeds");
}
