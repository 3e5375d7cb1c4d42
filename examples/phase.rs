use corplex::corpus::{self, CorpusSpec, Item, ReadOptions};
use corplex::doc::Doc;
use corplex::metrics::readability::Counts;
use corplex::metrics::types::Types;
use corplex::text::syllables::Syllables;
use std::time::Instant;

fn main() {
    let spec: CorpusSpec = std::env::args().nth(1).unwrap().parse().unwrap();
    let opts = ReadOptions::default();
    let t = Instant::now();
    let mut items = Vec::new();
    corpus::read_spec(&spec, &opts, None, &mut |it: Item| {
        items.push(it.text);
        Ok(())
    })
    .unwrap();
    println!(
        "read {:.1} ms, {} items",
        t.elapsed().as_secs_f64() * 1e3,
        items.len()
    );
    let syl = Syllables::global();
    let mut docs: Vec<Doc> = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        docs = items.iter().map(|s| Doc::new(s.clone())).collect();
        println!("tokenize+split {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let mut c = Counts::default();
        for d in &docs {
            c.add(d, syl);
        }
        println!(
            "readability {:.1} ms ({} words)",
            t.elapsed().as_secs_f64() * 1e3,
            c.words
        );
        let t = Instant::now();
        let mut ty = Types::default();
        for d in &docs {
            ty.add(d, false);
        }
        println!("types {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
    let t = Instant::now();
    let mut n = 0u64;
    for d in &docs {
        for w in d.text.split_whitespace() {
            n += syl.count(&w.to_lowercase()) as u64;
        }
    }
    let words: Vec<String> = docs
        .iter()
        .flat_map(|d| {
            d.text
                .split_whitespace()
                .map(|w| w.to_lowercase())
                .collect::<Vec<_>>()
        })
        .collect();
    for _ in 0..2 {
        let t = Instant::now();
        let mut m = 0u64;
        for w in &words {
            m += syl.count(w) as u64;
        }
        println!("direct count {:.1} ms {m}", t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let mut m = 0u64;
        syl.with_counter(|c| {
            for w in &words {
                m += c.count(w) as u64;
            }
        });
        println!("hot count {:.1} ms {m}", t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "plain syllable count {:.1} ms {n}",
        t.elapsed().as_secs_f64() * 1e3
    );
}
