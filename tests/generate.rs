//! `corplex generate` against a real HTTP server in the test process
//! (`corplex::generate::mock`) whose answers are a deterministic function of
//! the request, with scripted faults: malformed lists, invented objects,
//! missing ACTION, 429 with Retry-After, 500s, a stalled response, a
//! truncated body, and SIGKILL-and-resume runs. No test contacts the network.
#![cfg(feature = "planning")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::corplex;
use corplex::generate::mock::{MockServer, Reply};
use serde_json::Value;

const COLOURS: [&str; 4] = ["Green", "Red", "Yellow", "Blue"];
const SHAPES: [&str; 7] = [
    "star",
    "moon",
    "crescent",
    "pentagon",
    "square",
    "circle",
    "semicircle",
];
const SPOTS: [&str; 6] = [
    "TOP LEFT CORNER",
    "TOP RIGHT CORNER",
    "BOTTOM LEFT CORNER",
    "BOTTOM RIGHT CORNER",
    "MIDDLE OF THE TABLE",
    "LEFT SIDE",
];

fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

fn tabletop_universe() -> Vec<String> {
    let mut v = Vec::new();
    for c in COLOURS {
        for s in SHAPES {
            v.push(format!("{c} {s} block"));
        }
        v.push(format!("{c} cube"));
        v.push(format!("{c} bowl"));
    }
    v
}

fn prompt_of(body: &Value) -> String {
    body["messages"]
        .as_array()
        .and_then(|m| m.last())
        .and_then(|m| m["content"].as_str())
        .unwrap_or("")
        .to_string()
}

/// `- X` lines after `## Object list`.
fn listed_objects(prompt: &str) -> Vec<String> {
    let tail = prompt.rsplit("## Object list").next().unwrap_or("");
    tail.lines()
        .filter_map(|l| l.strip_prefix("- "))
        .map(str::to_string)
        .collect()
}

/// The last `Key= value` line.
fn last_field(prompt: &str, key: &str) -> String {
    prompt
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or("")
        .trim()
        .to_string()
}

fn parse_pylist(s: &str) -> Vec<String> {
    s.trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(',')
        .map(|x| x.trim().trim_matches(['\'', '"']).to_string())
        .filter(|x| !x.is_empty())
        .collect()
}

/// The scripted LLM: a pure function of the request.
fn script(body: &Value) -> Reply {
    let p = prompt_of(body);
    let h = fnv(&p);
    if p.contains("new objects as a numbered list") {
        let n: usize = p
            .split("Write ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(5);
        let have = listed_objects(&p);
        let mut out = String::from("Here are some objects:\n");
        let mut k = 1;
        // A duplicate, an object outside the domain pattern, then new ones.
        out.push_str(&format!("{k}. {}: already there\n", have[0]));
        k += 1;
        out.push_str(&format!("{k}. Purple star block: wrong colour\n"));
        k += 1;
        let kitchen = p.contains("kitchen");
        let fresh: Vec<String> = if kitchen {
            [
                "Whisk", "Sponge", "Ladle", "Apron", "Spatula", "Colander", "Kettle", "Mug",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect()
        } else {
            tabletop_universe()
        };
        for o in fresh
            .iter()
            .filter(|o| !have.iter().any(|x| x.eq_ignore_ascii_case(o)))
            .take(n + 1)
        {
            out.push_str(&format!("{k}. {o}: light enough to lift\n"));
            k += 1;
        }
        return Reply::chat(out);
    }
    if p.contains("different commands as a numbered list") {
        let objs = listed_objects(&p);
        let kitchen = p.contains("kitchen");
        let mut out = String::new();
        let mut state = h;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as usize
        };
        for i in 0..20 {
            let line = match i {
                3 => "Put the red bowl somewhere nice".to_string(),
                7 => "(Purple cube), Lift the purple cube.".to_string(),
                9 if kitchen => "(Pizza stone, Knife), Cut a pizza on the pizza stone.".to_string(),
                13 if !kitchen => "(Blue semicircle block), Put the blue semicircle block in the middle.".to_string(),
                11 => "(Red square block, Red bowl), Put the red square block in the bowl of the same colour.".to_string(),
                _ => {
                    let a = &objs[next() % objs.len()];
                    let spot = SPOTS[next() % SPOTS.len()].to_lowercase();
                    format!("({a}), Move the {} to the {spot}.", a.to_lowercase())
                }
            };
            out.push_str(&format!("{}. {line}\n", i + 1));
        }
        return Reply::chat(out);
    }
    if p.contains("Step <k>.") {
        let objects = parse_pylist(&last_field(&p, "Objects="));
        let command = last_field(&p, "Command=");
        let c = fnv(&command);
        let target = objects.first().cloned().unwrap_or_default().to_uppercase();
        let spot = SPOTS[(c % 6) as usize];
        let flexible = p.contains("Required Objects= [<OBJECT>");
        let (a1, a2) = if flexible {
            ("Pick", "Place")
        } else {
            ("PICK", "PLACE")
        };
        let mut s1 = format!("Step 1. PICK up the {target}. (ACTION: {a1} | TARGET: {target})");
        let mut s2 =
            format!("Step 2. PLACE the object at the {spot}. (ACTION: {a2} | TARGET: {spot})");
        let mut finish = "stop";
        match c % 10 {
            0 => s2 = format!("Step 2. PLACE the object at the {spot}."),
            1 if !flexible => {
                s1 = format!("Step 1. SPIN the {target}. (ACTION: SPIN | TARGET: {target})")
            }
            2 => return Reply::chat(""),
            3 => finish = "length",
            _ => {}
        }
        let mut out = String::new();
        if flexible && c % 10 != 4 {
            let mut req: Vec<String> = objects.iter().take(2).cloned().collect();
            if c.is_multiple_of(3) {
                req.push("Dish rack".into());
            }
            out.push_str(&format!("Required Objects= {:?}\n", req));
        }
        out.push_str(&format!("{s1}\n{s2}\n"));
        return Reply::Chat {
            content: out,
            finish: finish.into(),
        };
    }
    Reply::Status {
        code: 400,
        retry_after: None,
        body: "{\"error\":\"unknown prompt\"}".into(),
    }
}

/// The script with transport faults by arrival number.
fn faulty(body: &Value, n: usize) -> Reply {
    match n {
        1 => Reply::Status {
            code: 429,
            retry_after: Some("1".into()),
            body: "{\"error\":\"rate limited\"}".into(),
        },
        3 => Reply::Status {
            code: 500,
            retry_after: None,
            body: "oops".into(),
        },
        5 => Reply::Stall(Duration::from_secs(3)),
        7 => Reply::Truncated("Step 1. PICK up".into()),
        9 => Reply::Status {
            code: 503,
            retry_after: Some("0".into()),
            body: String::new(),
        },
        _ => script(body),
    }
}

fn domain_copy(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("corpora/domains/{name}.toml"));
    let mut text = std::fs::read_to_string(src).unwrap();
    for (a, b) in edits {
        assert!(text.contains(a), "{a} not in {name}.toml");
        text = text.replace(a, b);
    }
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn small_tabletop(dir: &Path) -> PathBuf {
    domain_copy(
        dir,
        "tabletop",
        &[("objects = 36", "objects = 12"), ("wave = 8", "wave = 2")],
    )
}

fn gen_args<'a>(stage: &'a str, domain: &'a str, out: &'a str, url: &'a str) -> Vec<&'a str> {
    vec![
        "generate",
        stage,
        "--domain",
        domain,
        "--out",
        out,
        "--base-url",
        url,
        "--model",
        "mock-model",
        "--api-key-env",
        "CORPLEX_TEST_NO_SUCH_KEY",
        "--seed",
        "7",
        "--concurrency",
        "4",
        "--timeout",
        "1",
        "--retry-base-ms",
        "20",
        "--retry-max-ms",
        "2000",
        "-q",
    ]
}

/// Replace the value after `flag`.
fn set<'a>(a: &mut [&'a str], flag: &str, value: &'a str) {
    let i = a.iter().position(|x| *x == flag).unwrap();
    a[i + 1] = value;
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({:?}):\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&read(p)).unwrap()
}

#[test]
fn all_stages_fixed_domain_with_drops_and_faults() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = small_tabletop(tmp.path());
    let dom = dom.to_str().unwrap();
    let clean_dir = tmp.path().join("clean");
    let faulty_dir = tmp.path().join("faulty");

    let clean = MockServer::start(|b, _| script(b)).unwrap();
    let url = clean.url();
    let mut a = gen_args("all", dom, clean_dir.to_str().unwrap(), &url);
    a.extend(["--count", "40"]);
    ok(&corplex(&a), "clean run");

    let bad = MockServer::start(faulty).unwrap();
    let url2 = bad.url();
    let mut a = gen_args("all", dom, faulty_dir.to_str().unwrap(), &url2);
    a.extend(["--count", "40"]);
    ok(&corplex(&a), "faulty run");
    // Five faults, each cost one more request; the dataset is unchanged.
    assert!(bad.received() >= clean.received() + 5);
    for f in [
        "Dataset.json",
        "dataset.jsonl",
        "objects.json",
        "commands.json",
        "drops.json",
    ] {
        assert_eq!(
            read(&clean_dir.join(f)),
            read(&faulty_dir.join(f)),
            "{f} differs with transport faults"
        );
    }

    let objects = json(&clean_dir.join("objects.json"));
    let names: Vec<&str> = objects["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 12);
    assert!(!names.contains(&"Purple star block"));
    let commands = json(&clean_dir.join("commands.json"));
    assert_eq!(commands["commands"].as_array().unwrap().len(), 40);

    let ds = json(&clean_dir.join("Dataset.json"));
    assert_eq!(ds["place"], "tabletop");
    let cmds = ds["high_instructions"].as_array().unwrap();
    let steps = ds["steps"].as_array().unwrap();
    let used = ds["used_objects"].as_array().unwrap();
    let table = ds["objects_on_table"].as_array().unwrap();
    assert!(
        !cmds.is_empty() && cmds.len() < 40,
        "some plans must be dropped"
    );
    assert_eq!(steps.len(), cmds.len());
    for i in 0..cmds.len() {
        let u = used[i].as_array().unwrap();
        let t = table[i].as_array().unwrap();
        assert!(
            t.len() == u.len() + 1 || t.len() == u.len() + 3,
            "record {i}: {t:?} vs {u:?}"
        );
        assert!(u.iter().all(|x| t.contains(x)));
        for s in steps[i].as_array().unwrap() {
            let s = s.as_str().unwrap();
            assert!(
                s.contains("(ACTION: PICK |") || s.contains("(ACTION: PLACE |"),
                "{s}"
            );
        }
    }
    // The JSONL has one structured record per command kept.
    let jsonl = read(&clean_dir.join("dataset.jsonl"));
    assert_eq!(jsonl.lines().count(), cmds.len());
    let r0: Value = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
    assert!(r0["steps"][0]["action"].is_string() && r0["steps"][0]["targets"].is_array());
    // Readable back by the shared reader.
    let back = corplex::cost::Dataset::read(&clean_dir.join("Dataset.json")).unwrap();
    assert_eq!(back.records.len(), cmds.len());

    // Every drop has its reason counted.
    let drops = json(&clean_dir.join("drops.json"));
    let count = |stage: &str, reason: &str| {
        drops[stage]["dropped"][reason]["count"]
            .as_u64()
            .unwrap_or(0)
    };
    assert!(count("objects", "line outside the numbered list") >= 1);
    assert!(count("objects", "object already in the list") >= 1);
    assert!(count("objects", "object outside the domain pattern") >= 1);
    assert!(count("commands", "command not in `(objects), instruction` form") >= 1);
    assert!(count("commands", "object outside the domain pattern") >= 1);
    assert!(count("commands", "copy of a prompt example") >= 1);
    assert!(count("commands", "object outside the list") >= 1);
    assert!(count("commands", "near-duplicate command") >= 1);
    assert!(count("steps", "step without `(ACTION: … | TARGET: …)`") >= 1);
    assert!(count("steps", "action outside the allowed set") >= 1);
    assert!(count("steps", "empty output") >= 1);
    assert!(count("steps", "truncated output (finish_reason=length)") >= 1);
    let kept = drops["steps"]["kept"].as_u64().unwrap() as usize;
    let dropped: u64 = drops["steps"]["dropped"]
        .as_object()
        .unwrap()
        .values()
        .map(|d| d["count"].as_u64().unwrap())
        .sum();
    assert_eq!(kept, cmds.len());
    assert_eq!(
        kept as u64 + dropped,
        40,
        "every command is kept or counted as dropped"
    );

    // The analyze COST reader reads the generated dataset in both views.
    let ds_path = clean_dir.join("Dataset.json");
    for view in ["commands", "steps"] {
        let spec = format!("{}#{view}", ds_path.display());
        let corpora = common::analyze_json(&["--metrics", "readability,types", &spec]);
        let items = corpora[0]["items"].as_u64().unwrap() as usize;
        let want = if view == "commands" {
            cmds.len()
        } else {
            steps.iter().map(|s| s.as_array().unwrap().len()).sum()
        };
        assert_eq!(items, want, "{view}");
    }

    // The same seed and answers give the same dataset; another seed does not.
    let other = tmp.path().join("seed8");
    let mut a = gen_args("all", dom, other.to_str().unwrap(), &url);
    a.extend(["--count", "40"]);
    let i = a.iter().position(|x| *x == "7").unwrap();
    a[i] = "8";
    ok(&corplex(&a), "seed 8");
    assert_ne!(
        read(&other.join("Dataset.json")),
        read(&clean_dir.join("Dataset.json"))
    );
}

#[test]
fn stages_run_one_by_one_and_flexible_objects_fold_back() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain_copy(tmp.path(), "kitchen", &[("objects = 80", "objects = 12")]);
    let dom = dom.to_str().unwrap();
    let out = tmp.path().join("k");
    let o = out.to_str().unwrap();
    let server = MockServer::start(|b, _| script(b)).unwrap();
    let url = server.url();
    ok(&corplex(&gen_args("objects", dom, o, &url)), "objects");
    let objects = json(&out.join("objects.json"));
    assert_eq!(objects["objects"].as_array().unwrap().len(), 12);
    let mut a = gen_args("commands", dom, o, &url);
    a.extend(["--count", "30"]);
    ok(&corplex(&a), "commands");
    let commands = json(&out.join("commands.json"));
    let listed: Vec<&str> = commands["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    // Flexible: invented objects are folded into the list, not dropped.
    assert!(listed.contains(&"Pizza stone"), "{listed:?}");
    assert!(listed.contains(&"Purple cube"), "{listed:?}");
    ok(&corplex(&gen_args("steps", dom, o, &url)), "steps");
    let ds = json(&out.join("Dataset.json"));
    let all: Vec<&str> = ds["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect();
    assert!(
        all.contains(&"Dish rack"),
        "Required Objects fold into the list"
    );
    let drops = json(&out.join("drops.json"));
    assert!(
        drops["steps"]["dropped"]["no `Required Objects=` line"]["count"]
            .as_u64()
            .unwrap()
            >= 1
    );
    assert!(drops["commands"]["folded_objects"].as_u64().unwrap() >= 2);
    let used = ds["used_objects"].as_array().unwrap();
    assert!(used
        .iter()
        .any(|u| u.as_array().unwrap().iter().any(|x| x == "Dish rack")));

    // A stage rerun without --resume over its own journal entries is refused.
    let again = corplex(&gen_args("steps", dom, o, &url));
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    // With --resume everything is answered from the journal.
    let before = server.received();
    let mut a = gen_args("steps", dom, o, &url);
    a.push("--resume");
    let before_ds = read(&out.join("Dataset.json"));
    ok(&corplex(&a), "steps --resume");
    assert_eq!(
        server.received(),
        before,
        "resume of a finished stage sends nothing"
    );
    assert_eq!(read(&out.join("Dataset.json")), before_ds);
}

/// Run `all` and SIGKILL it once the server has answered `k` requests (later
/// requests are held until the kill), then resume; the dataset must equal
/// the uninterrupted run's.
fn kill_after(k: usize, dom: &str, out: &Path, reference: &Path, cut_journal: bool) {
    let gate = Arc::new(AtomicBool::new(false));
    let g = gate.clone();
    let server = MockServer::start(move |b, n| {
        if n >= k {
            while !g.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        script(b)
    })
    .unwrap();
    let url = server.url();
    let o = out.to_str().unwrap();
    let mut a = gen_args("all", dom, o, &url);
    a.extend(["--count", "30"]);
    set(&mut a, "--timeout", "60");
    let mut child = Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(&a)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while server.answered() < k || server.received() <= k {
        if let Some(st) = child.try_wait().unwrap() {
            panic!("child ended before the kill point {k}: {st:?}");
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "kill point {k} never reached"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    gate.store(true, Ordering::SeqCst);
    assert!(!out.join("Dataset.json").exists(), "killed before the end");
    let journal = out.join("journal.jsonl");
    if cut_journal {
        // A kill in the middle of a journal write leaves a partial line.
        let mut j = std::fs::read(&journal).unwrap_or_default();
        j.extend_from_slice(b"{\"key\":\"steps/000003\",\"hash\":\"00");
        std::fs::write(&journal, j).unwrap();
    }
    // Without --resume the old run is not silently mixed in.
    if read(&journal).contains("\"response\"") {
        let refused = corplex(&a);
        assert_eq!(refused.status.code(), Some(2), "k={k}");
    }
    let mut r = a.clone();
    r.push("--resume");
    ok(&corplex(&r), "resume");
    for f in [
        "Dataset.json",
        "dataset.jsonl",
        "commands.json",
        "objects.json",
        "drops.json",
    ] {
        let mut want = read(&reference.join(f));
        let mut got = read(&out.join(f));
        if f == "drops.json" {
            // Request/replay counters differ by design; the rest must not.
            let strip = |s: &str| {
                let mut v: Value = serde_json::from_str(s).unwrap();
                for st in v.as_object_mut().unwrap().values_mut() {
                    st.as_object_mut().unwrap().remove("replayed");
                }
                v.to_string()
            };
            want = strip(&want);
            got = strip(&got);
        }
        assert_eq!(got, want, "{f} differs after kill at {k} and resume");
    }
    // Nothing duplicated: each key has one answer in the journal.
    let mut keys = std::collections::HashSet::new();
    for line in read(&journal).lines() {
        let e: Value = serde_json::from_str(line).unwrap();
        if e.get("response").is_some() {
            assert!(
                keys.insert(e["key"].as_str().unwrap().to_string()),
                "duplicate {}",
                e["key"]
            );
        }
    }
}

#[test]
fn sigkill_at_any_stage_then_resume_gives_the_same_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = small_tabletop(tmp.path());
    let dom = dom.to_str().unwrap();
    let reference = tmp.path().join("ref");
    let server = MockServer::start(|b, _| script(b)).unwrap();
    let url = server.url();
    let mut a = gen_args("all", dom, reference.to_str().unwrap(), &url);
    a.extend(["--count", "30"]);
    set(&mut a, "--timeout", "60");
    ok(&corplex(&a), "reference run");
    let total = server.received();
    // Objects stage (0, 1), commands waves (2, 4), steps (9, 20), near the end.
    for (i, &k) in [0, 1, 2, 4, 9, 20, total - 2].iter().enumerate() {
        let out = tmp.path().join(format!("kill{k}"));
        kill_after(k, dom, &out, &reference, i % 2 == 1);
    }
}

#[test]
fn retry_after_is_honoured_and_failures_stop_then_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = small_tabletop(tmp.path());
    let dom = dom.to_str().unwrap();
    // 429 with Retry-After: 1 on the first request: the retry waits at
    // least a second even though the backoff base is 1 ms.
    let times = Arc::new(std::sync::Mutex::new(Vec::new()));
    let t2 = times.clone();
    let server = MockServer::start(move |b, n| {
        t2.lock().unwrap().push(Instant::now());
        if n == 0 {
            Reply::Status {
                code: 429,
                retry_after: Some("1".into()),
                body: String::new(),
            }
        } else {
            script(b)
        }
    })
    .unwrap();
    let url = server.url();
    let out = tmp.path().join("o");
    let mut a = gen_args("objects", dom, out.to_str().unwrap(), &url);
    let i = a.iter().position(|x| *x == "20").unwrap();
    a[i] = "1";
    ok(&corplex(&a), "objects after 429");
    let t = times.lock().unwrap();
    assert!(
        t[1] - t[0] >= Duration::from_millis(990),
        "Retry-After not honoured"
    );
    drop(t);

    // A server that keeps failing: the run stops with exit 1 after its
    // retries, keeps what it got, and a resume against a healthy server
    // completes with the dataset of an uninterrupted run.
    let down = MockServer::start(|b, _| {
        if prompt_of(b).contains("Step <k>.") && fnv(&prompt_of(b)).is_multiple_of(4) {
            Reply::Status {
                code: 500,
                retry_after: None,
                body: "down".into(),
            }
        } else {
            script(b)
        }
    })
    .unwrap();
    let durl = down.url();
    let out = tmp.path().join("d");
    let mut a = gen_args("all", dom, out.to_str().unwrap(), &durl);
    a.extend(["--count", "20", "--retries", "2"]);
    let r = corplex(&a);
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("failed after 2 retries") && err.contains("--resume"),
        "{err}"
    );
    assert!(!out.join("Dataset.json").exists());
    let good = MockServer::start(|b, _| script(b)).unwrap();
    let gurl = good.url();
    let mut a = gen_args("all", dom, out.to_str().unwrap(), &gurl);
    a.extend(["--count", "20", "--resume"]);
    ok(&corplex(&a), "resume after failures");
    let reference = tmp.path().join("r");
    let mut a = gen_args("all", dom, reference.to_str().unwrap(), &gurl);
    a.extend(["--count", "20"]);
    ok(&corplex(&a), "reference");
    assert_eq!(
        read(&out.join("Dataset.json")),
        read(&reference.join("Dataset.json"))
    );

    // --skip-failed drops them under a reason instead.
    let out = tmp.path().join("s");
    let mut a = gen_args("all", dom, out.to_str().unwrap(), &durl);
    a.extend(["--count", "20", "--retries", "0", "--skip-failed"]);
    ok(&corplex(&a), "skip-failed");
    let drops = json(&out.join("drops.json"));
    assert!(
        drops["steps"]["dropped"]["request failed after retries"]["count"]
            .as_u64()
            .unwrap()
            >= 1
    );
}

#[test]
fn api_key_is_sent_but_never_written() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = small_tabletop(tmp.path());
    let server = MockServer::start(|b, _| script(b)).unwrap();
    let url = server.url();
    let out = tmp.path().join("o");
    let mut a = gen_args("all", dom.to_str().unwrap(), out.to_str().unwrap(), &url);
    let i = a
        .iter()
        .position(|x| *x == "CORPLEX_TEST_NO_SUCH_KEY")
        .unwrap();
    a[i] = "CORPLEX_TEST_KEY";
    a.extend(["--count", "10"]);
    let r = Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(&a)
        .env("CORPLEX_TEST_KEY", "sk-test-SECRET-123")
        .output()
        .unwrap();
    ok(&r, "with key");
    assert_eq!(
        server.last_authorization().as_deref(),
        Some("Bearer sk-test-SECRET-123")
    );
    assert!(!String::from_utf8_lossy(&r.stderr).contains("SECRET"));
    for e in std::fs::read_dir(&out).unwrap() {
        let p = e.unwrap().path();
        assert!(
            !read(&p).contains("SECRET"),
            "{} holds the key",
            p.display()
        );
    }
    // The OpenAI default needs a key.
    let r = corplex(&[
        "generate",
        "objects",
        "--domain",
        dom.to_str().unwrap(),
        "--out",
        tmp.path().join("x").to_str().unwrap(),
        "--api-key-env",
        "CORPLEX_TEST_NO_SUCH_KEY",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("CORPLEX_TEST_NO_SUCH_KEY"));
}

#[test]
fn dry_run_prints_prompts_and_templates_can_be_overridden() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpora/domains/tabletop.toml");
    let out = tmp.path().join("o");
    let r = corplex(&[
        "generate",
        "all",
        "--domain",
        dom.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--dry-run",
    ]);
    ok(&r, "dry run");
    let s = String::from_utf8_lossy(&r.stdout);
    for section in [
        "## Situation",
        "## Object conditions",
        "## Robot information",
        "## Output template",
        "## Example of output",
        "## Notes",
        "## Object list",
        "===== objects/000 =====",
        "===== commands/w000/00 =====",
        "===== steps/000000 =====",
        "(ACTION: <ACTION> | TARGET: <TARGETS>)",
        "Objects= ['",
    ] {
        assert!(s.contains(section), "{section} missing from dry run");
    }
    assert!(!out.exists(), "a dry run writes nothing");

    // --templates replaces the prompts; the server sees the edited text.
    let tdir = tmp.path().join("t");
    std::fs::create_dir(&tdir).unwrap();
    for n in ["objects", "commands", "steps_fixed", "steps_flexible"] {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("corpora/prompts/{n}.j2"));
        let text = read(&src).replace("## Situation", "## Situation (edited)");
        std::fs::write(tdir.join(format!("{n}.j2")), text).unwrap();
    }
    let seen = Arc::new(AtomicBool::new(false));
    let s2 = seen.clone();
    let server = MockServer::start(move |b, _| {
        if prompt_of(b).contains("## Situation (edited)") {
            s2.store(true, Ordering::SeqCst);
        }
        script(b)
    })
    .unwrap();
    let url = server.url();
    let small = small_tabletop(tmp.path());
    let mut a = gen_args(
        "objects",
        small.to_str().unwrap(),
        out.to_str().unwrap(),
        &url,
    );
    a.extend(["--templates", tdir.to_str().unwrap()]);
    ok(&corplex(&a), "custom templates");
    assert!(seen.load(Ordering::SeqCst));
    // A template with an undefined variable is a usage error naming the file.
    std::fs::write(tdir.join("objects.j2"), "{{ no_such_thing }}").unwrap();
    let out2 = tmp.path().join("o2");
    set(&mut a, "--out", out2.to_str().unwrap());
    let r = corplex(&a);
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(e.contains("objects.j2"), "{e}");
}

#[test]
fn bad_domain_and_missing_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = domain_copy(
        tmp.path(),
        "tabletop",
        &[("objects_per_prompt = 5", "objects_per_prompt = \"five\"")],
    );
    let r = corplex(&[
        "generate",
        "all",
        "--domain",
        bad.to_str().unwrap(),
        "--dry-run",
    ]);
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.contains("tabletop.toml:")
            && (e.contains("objects_per_prompt") || e.contains("invalid type")),
        "{e}"
    );
    let bad = domain_copy(
        tmp.path(),
        "tabletop",
        &[(
            "(ACTION: PICK | TARGET: RED SQUARE BLOCK)",
            "(ACTION: PICK)",
        )],
    );
    let r = corplex(&[
        "generate",
        "all",
        "--domain",
        bad.to_str().unwrap(),
        "--dry-run",
    ]);
    assert_eq!(r.status.code(), Some(2));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(
        e.contains("field `sample_steps[0].steps[0]`") && e.contains("TARGET"),
        "{e}"
    );
    let dom = small_tabletop(tmp.path());
    let server = MockServer::start(|b, _| script(b)).unwrap();
    let url = server.url();
    let out = tmp.path().join("empty");
    let r = corplex(&gen_args(
        "steps",
        dom.to_str().unwrap(),
        out.to_str().unwrap(),
        &url,
    ));
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("commands.json"));
    // A 401 stops the run at once (exit 1) instead of retrying every request.
    let deny = MockServer::start(|_, _| Reply::Status {
        code: 401,
        retry_after: None,
        body: "{\"error\":\"bad key\"}".into(),
    })
    .unwrap();
    let durl = deny.url();
    let r = corplex(&gen_args(
        "all",
        dom.to_str().unwrap(),
        tmp.path().join("d").to_str().unwrap(),
        &durl,
    ));
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("401"));
    assert_eq!(deny.received(), 1);
}
