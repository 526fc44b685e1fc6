//! The `odah` command line: parses arguments, calls the library, prints.

fn main() {
    println!("odah");
}
