mod train;
#[test]
fn scratch() {
    let p = std::env::var("SCRATCH").unwrap();
    let sets: Vec<String> = std::env::var("SETS").unwrap_or_default().split_whitespace().map(String::from).collect();
    let dir = train::scratch("scratch");
    match train::run_with(std::path::Path::new(&p), &sets, &dir.join("run")) {
        Ok((v, out)) => println!("{out}\n=> {v:?}"),
        Err(e) => println!("ERR {e}"),
    }
}
