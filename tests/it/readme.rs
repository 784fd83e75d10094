//! The README shows what the code declares.

use mavlaunch::supervisor::{mermaid, states::TRANSITIONS};

#[test]
fn the_readme_flowchart_is_the_generated_one() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let begin = readme
        .find("<!-- flowchart:begin -->\n```mermaid\n")
        .expect("the README has the flowchart's begin marker");
    let end = readme
        .find("```\n<!-- flowchart:end -->")
        .expect("and its end marker");
    let shown = &readme[begin + "<!-- flowchart:begin -->\n```mermaid\n".len()..end];
    assert_eq!(
        shown,
        mermaid(TRANSITIONS),
        "README.md's flowchart is stale: paste `cargo run --release -- graph` between the markers"
    );
}

#[test]
fn every_state_but_the_terminal_ones_has_successors() {
    use mavlaunch::supervisor::StateId;
    for state in StateId::ALL {
        let declared = TRANSITIONS.iter().find(|(s, _)| *s == state);
        assert_eq!(declared.is_some(), !state.is_terminal(), "{state}");
    }
    // The flowchart is a path to Done with one planned way out, no
    // feasible launch: where the base stopped (PlanLaunch) or from any base
    // pose near the site (Reposition).
    let to_aborted: Vec<_> = TRANSITIONS
        .iter()
        .filter(|(_, to)| to.contains(&StateId::Aborted))
        .map(|(s, _)| *s)
        .collect();
    assert_eq!(to_aborted, [StateId::PlanLaunch, StateId::Reposition]);
}
