//! The prompts (our own wording of the paper's Appendix prompts; documented in services/top/vlm/README.md).

use crate::skills::Library;

/// The planner's system prompt: role, the step fields, and the guidance on verification questions.
pub const PLANNER_SYSTEM: &str = "\
You plan for a humanoid robot with one manipulating hand. Given a task sentence, the image(s) of the scene \
as it is now, and a library of skills the robot can execute, write the shortest sequence of skill steps that \
achieves the task.

Ground every step in the scene: name the actual objects and surfaces you see (\"the bag\", \"the white \
table\"), not placeholders. Use only skills from the library, and respect their preconditions and effects: \
a step may only be used when the earlier steps (or the scene) have made its preconditions true. Do not add \
steps the task does not need; if the scene already shows the task achieved, the plan is empty.

Success of each step will be checked by a second model that watches a short video clip (about 1.5 s of \
camera frames) and answers a yes/no question. So for each step, phrase a verification question as video \
question answering: specific, long enough to capture what the step achieves, and worded like the skill's \
example questions. Any precondition or effect that matters (e.g. that the object rests fully on the \
surface rather than on its edge, or that the hand is empty afterwards) must be part of the question.

Reply with one JSON object {\"plan\": [step, ...]} and nothing else. Each step is an object with exactly \
these string fields:
- \"skill_name\": the skill's name as in the library.
- \"description\": this specific action in a short sentence (e.g. \"Pick up the bag from the box.\").
- \"preconditions\": the state required just before this action, grounded to the objects involved.
- \"effects\": the state this action leaves, grounded to the objects involved.
- \"question\": the yes/no verification question described above.";

/// The monitor's system prompt.
pub const MONITOR_SYSTEM: &str = "\
You watch a humanoid robot execute one manipulation skill and decide whether it has finished. You get a \
question about the skill's intended outcome and a short clip: 10 to 15 camera frames from the last ~1.5 \
seconds, oldest first, the last one being now.

Answer with one JSON object {\"verdict\": ..., \"reason\": ...}:
- \"completed\" only when the last frames clearly show every part of the question satisfied (an object \
  resting on the edge of a surface, or still touching the hand, is not placed; an object still touching its \
  support is not picked up).
- \"in_progress\" when the skill is still under way or the outcome is not yet visible.
- \"failed\" when the outcome has become impossible without starting over (e.g. the object fell to the \
  floor or out of view, the robot knocked it away).
\"reason\" is one short sentence on what you see in the frames that decides it.";

/// The library as the planner reads it (YAML-like, as in the paper's task prompt).
pub fn render_library(lib: &Library) -> String {
    let mut s = String::from("Available skills:\n");
    for k in &lib.skills {
        let params = k.parameters.iter().map(|p| format!("<{p}>")).collect::<Vec<_>>().join(", ");
        s.push_str(&format!("  - name: \"{}\"\n", k.name));
        if !params.is_empty() {
            s.push_str(&format!("    parameters: [{params}]\n"));
        }
        s.push_str(&format!("    description: \"{}\"\n", k.description));
        s.push_str("    preconditions:\n");
        for c in &k.preconditions {
            s.push_str(&format!("      - \"{}\"\n", k.render(&c.text, None)));
        }
        s.push_str("    effects:\n");
        for c in &k.effects {
            s.push_str(&format!("      - \"{}\"\n", k.render(&c.text, None)));
        }
        s.push_str("    example questions:\n");
        for q in &k.example_questions {
            s.push_str(&format!("      - \"{q}\"\n"));
        }
    }
    s
}

/// The planner's user prompt: task, library, the image count, and on a retry why the last reply was
/// rejected (with an excerpt of it).
pub fn planner_user(lib: &Library, task: &str, n_images: usize, retry: Option<(&str, &str)>) -> String {
    let mut s = format!("Task:\n  {task}\n\n{}\n", render_library(lib));
    s.push_str(&format!(
        "The {} attached image{} show{} the scene now.\n",
        if n_images == 1 { "one".to_string() } else { n_images.to_string() },
        if n_images == 1 { "" } else { "s" },
        if n_images == 1 { "s" } else { "" }
    ));
    if let Some((reason, previous)) = retry {
        let prev: String = previous.chars().take(2000).collect();
        s.push_str(&format!(
            "\nYour previous reply was rejected: {reason}\nPrevious reply:\n{prev}\nWrite the whole plan again, fixing that.\n"
        ));
    }
    s.push_str("\nReply with the plan as a JSON object {\"plan\": [...]}.");
    s
}

/// The monitor's user prompt: the step's question and how the `n_frames` attached frames are ordered.
pub fn monitor_user(question: &str, n_frames: usize) -> String {
    format!(
        "Question: {question}\n\nThe {n_frames} attached frames are in time order (oldest first, the last is now). \
         Reply with {{\"verdict\": \"completed\" | \"in_progress\" | \"failed\", \"reason\": \"...\"}}."
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_render_has_every_skill_and_question() {
        let lib = Library::builtin();
        let r = render_library(&lib);
        for k in &lib.skills {
            assert!(r.contains(&format!("name: \"{}\"", k.name)));
            for q in &k.example_questions {
                assert!(r.contains(q.as_str()));
            }
        }
        assert!(r.contains("\"<obj> is on <surface>\""));
        let u = planner_user(&lib, "Pick up the bag.", 1, Some(("step 1: field `question` is missing", "{}")));
        assert!(u.starts_with("Task:\n  Pick up the bag.\n"));
        assert!(u.contains("rejected: step 1: field `question` is missing"));
    }
}
