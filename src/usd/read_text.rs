//! Decoding the subset of the `.usda` text format that [`super::text`] writes into [`LayerData`]:
//! layer metadata, `def`/`over` prims with metadata, attributes (declarations, defaults,
//! `.timeSamples`, metadata), relationships, and the values those hold (numbers, strings, tokens,
//! assets, paths, arrays, tuples, dictionaries). Anything else is an error naming the line.

use super::read::{FieldValue, LayerData, Spec, SpecType};

type Result<T> = std::result::Result<T, String>;

/// Values nest at most this deep.
const MAX_NESTING: usize = 16;

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Word(String),
    Number(f64),
    Str(String),
    Asset(String),
    Path(String),
    Punct(char),
}

fn tokenize(text: &str) -> Result<Vec<(Token, usize)>> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let (mut i, mut line) = (0usize, 1usize);
    while i < bytes.len() {
        let c = bytes[i];
        match c {
            b'\n' => {
                line += 1;
                i += 1;
            }
            b' ' | b'\t' | b'\r' => i += 1,
            b'#' => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            b'"' => {
                let mut s = Vec::new();
                i += 1;
                loop {
                    let Some(&b) = bytes.get(i) else { return Err(format!("line {line}: unterminated string")) };
                    i += 1;
                    match b {
                        b'"' => break,
                        b'\n' => return Err(format!("line {line}: newline in a string")),
                        b'\\' => {
                            let Some(&e) = bytes.get(i) else { return Err(format!("line {line}: unterminated string")) };
                            i += 1;
                            match e {
                                b'n' => s.push(b'\n'),
                                b'r' => s.push(b'\r'),
                                b't' => s.push(b'\t'),
                                b'x' => {
                                    let hex = text.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok()).ok_or_else(|| format!("line {line}: bad \\x escape"))?;
                                    s.push(hex);
                                    i += 2;
                                }
                                other => s.push(other),
                            }
                        }
                        b => s.push(b),
                    }
                }
                out.push((Token::Str(String::from_utf8_lossy(&s).into_owned()), line));
            }
            b'@' => {
                let end = text[i + 1..].find(['@', '\n']).map(|e| e + i + 1).filter(|&e| bytes[e] == b'@').ok_or_else(|| format!("line {line}: unterminated asset path"))?;
                out.push((Token::Asset(text[i + 1..end].to_owned()), line));
                i = end + 1;
            }
            b'<' => {
                let end = text[i + 1..].find(['>', '\n']).map(|e| e + i + 1).filter(|&e| bytes[e] == b'>').ok_or_else(|| format!("line {line}: unterminated path"))?;
                out.push((Token::Path(text[i + 1..end].to_owned()), line));
                i = end + 1;
            }
            b'(' | b')' | b'{' | b'}' | b'[' | b']' | b'=' | b',' | b':' => {
                out.push((Token::Punct(c as char), line));
                i += 1;
            }
            b'-' | b'+' | b'.' | b'0'..=b'9' => {
                let start = i;
                i += 1;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || matches!(bytes[i], b'.' | b'-' | b'+')) {
                    if matches!(bytes[i], b'-' | b'+') && !matches!(bytes[i - 1], b'e' | b'E') {
                        break;
                    }
                    i += 1;
                }
                let word = &text[start..i];
                let value: f64 = word.parse().map_err(|_| format!("line {line}: bad number {word:?}"))?;
                out.push((Token::Number(value), line));
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || matches!(bytes[i], b'_' | b':' | b'.')) {
                    i += 1;
                }
                out.push((Token::Word(text[start..i].to_owned()), line));
            }
            other => return Err(format!("line {line}: unexpected character {:?}", other as char)),
        }
    }
    Ok(out)
}

/// An untyped value as written.
#[derive(Debug, Clone)]
enum Raw {
    Number(f64),
    Str(String),
    Asset(String),
    Path(String),
    Word(String),
    List(Vec<Raw>),
    Tuple(Vec<Raw>),
    Dict(Vec<(String, String, Raw)>),
}

struct Parser {
    tokens: Vec<(Token, usize)>,
    at: usize,
    layer: LayerData,
}

/// Decodes a text layer.
pub fn decode(bytes: &[u8]) -> Result<LayerData> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let first = text.lines().next().unwrap_or_default();
    if first.trim_end() != "#usda 1.0" {
        return Err(format!("first line is {first:?}, not \"#usda 1.0\""));
    }
    let mut p = Parser { tokens: tokenize(text)?, at: 0, layer: LayerData::default() };
    let mut root_fields = Vec::new();
    if p.eat('(') {
        while !p.eat(')') {
            let key = p.word()?;
            p.expect('=')?;
            let raw = p.raw(0)?;
            let name = if key == "doc" { "documentation".to_owned() } else { key };
            let value = match name.as_str() {
                "documentation" | "comment" => typed("string", raw),
                "defaultPrim" | "upAxis" => typed("token", raw),
                _ => typed("double", raw),
            };
            root_fields.push((name, value.map_err(|e| p.located(&e))?));
        }
    }
    let mut children = Vec::new();
    while p.at < p.tokens.len() {
        children.push(p.prim("/", 0)?);
    }
    if !children.is_empty() {
        root_fields.push(("primChildren".to_owned(), FieldValue::TokenVector(children)));
    }
    p.layer.specs.insert("/".to_owned(), Spec { spec_type: SpecType::PseudoRoot, fields: root_fields });
    Ok(p.layer)
}

/// Converts an untyped value to the type its declaration names.
fn typed(type_name: &str, raw: Raw) -> Result<FieldValue> {
    let number = |r: &Raw| match r {
        Raw::Number(x) => Ok(*x),
        Raw::Word(w) if w == "inf" || w == "-inf" || w == "nan" => w.parse::<f64>().map_err(|e| e.to_string()),
        other => Err(format!("expected a number, got {other:?}")),
    };
    let tuple = |r: &Raw, n: usize| -> Result<Vec<f64>> {
        match r {
            Raw::Tuple(items) if items.len() == n => items.iter().map(number).collect(),
            other => Err(format!("expected a {n}-tuple, got {other:?}")),
        }
    };
    let list = |r: Raw| match r {
        Raw::List(items) => Ok(items),
        other => Err(format!("expected a list for {type_name}, got {other:?}")),
    };
    let text = |r: &Raw| match r {
        Raw::Str(s) | Raw::Word(s) => Ok(s.clone()),
        other => Err(format!("expected a string, got {other:?}")),
    };
    Ok(match type_name {
        "bool" => FieldValue::Bool(match &raw {
            Raw::Word(w) => w == "true",
            other => number(other)? != 0.0,
        }),
        "double" | "float" | "half" | "timecode" => FieldValue::Double(number(&raw)?),
        "int" | "int64" | "uint" | "uint64" | "uchar" => FieldValue::Int(number(&raw)? as i64),
        "string" => FieldValue::String(text(&raw)?),
        "token" => FieldValue::Token(text(&raw)?),
        "asset" => match raw {
            Raw::Asset(s) => FieldValue::Asset(s),
            other => return Err(format!("expected an asset path, got {other:?}")),
        },
        "dictionary" => match raw {
            Raw::Dict(entries) => FieldValue::Dictionary(entries.into_iter().map(|(t, k, v)| typed(&t, v).map(|v| (k, v))).collect::<Result<_>>()?),
            other => return Err(format!("expected a dictionary, got {other:?}")),
        },
        "float[]" | "half[]" => FieldValue::Floats(list(raw)?.iter().map(|r| number(r).map(|x| x as f32)).collect::<Result<_>>()?),
        "double[]" | "timecode[]" => FieldValue::Doubles(list(raw)?.iter().map(number).collect::<Result<_>>()?),
        "int[]" => FieldValue::Ints(list(raw)?.iter().map(|r| number(r).map(|x| x as i32)).collect::<Result<_>>()?),
        "int64[]" => FieldValue::Int64s(list(raw)?.iter().map(|r| number(r).map(|x| x as i64)).collect::<Result<_>>()?),
        "float3[]" | "point3f[]" | "vector3f[]" | "normal3f[]" | "color3f[]" => {
            FieldValue::Vec3fs(list(raw)?.iter().map(|r| tuple(r, 3).map(|t| [t[0] as f32, t[1] as f32, t[2] as f32])).collect::<Result<_>>()?)
        }
        "double2[]" => FieldValue::Vec2ds(list(raw)?.iter().map(|r| tuple(r, 2).map(|t| [t[0], t[1]])).collect::<Result<_>>()?),
        "asset[]" => FieldValue::Assets(
            list(raw)?
                .into_iter()
                .map(|r| match r {
                    Raw::Asset(s) => Ok(s),
                    other => Err(format!("expected an asset path, got {other:?}")),
                })
                .collect::<Result<_>>()?,
        ),
        "token[]" | "string[]" => FieldValue::Tokens(list(raw)?.iter().map(text).collect::<Result<_>>()?),
        other => FieldValue::Unsupported(format!("{other} value")),
    })
}

impl Parser {
    fn line(&self) -> usize {
        self.tokens.get(self.at.min(self.tokens.len().saturating_sub(1))).map_or(0, |t| t.1)
    }

    fn located(&self, message: &str) -> String {
        format!("line {}: {message}", self.line())
    }

    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.at).map(|t| &t.0)
    }

    fn next(&mut self) -> Result<Token> {
        let t = self.tokens.get(self.at).map(|t| t.0.clone()).ok_or_else(|| "unexpected end of file".to_owned())?;
        self.at += 1;
        Ok(t)
    }

    fn eat(&mut self, c: char) -> bool {
        if self.peek() == Some(&Token::Punct(c)) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: char) -> Result<()> {
        if self.eat(c) { Ok(()) } else { Err(self.located(&format!("expected `{c}`, found {:?}", self.peek()))) }
    }

    fn word(&mut self) -> Result<String> {
        match self.next()? {
            Token::Word(w) => Ok(w),
            other => Err(self.located(&format!("expected a name, found {other:?}"))),
        }
    }

    fn string(&mut self) -> Result<String> {
        match self.next()? {
            Token::Str(s) => Ok(s),
            other => Err(self.located(&format!("expected a quoted name, found {other:?}"))),
        }
    }

    /// A type name: a word, optionally followed by `[]`.
    fn type_name(&mut self, first: String) -> Result<String> {
        if self.eat('[') {
            self.expect(']')?;
            Ok(format!("{first}[]"))
        } else {
            Ok(first)
        }
    }

    fn raw(&mut self, depth: usize) -> Result<Raw> {
        if depth > MAX_NESTING {
            return Err(self.located("values nest too deep"));
        }
        Ok(match self.next()? {
            Token::Number(x) => Raw::Number(x),
            Token::Str(s) => Raw::Str(s),
            Token::Asset(s) => Raw::Asset(s),
            Token::Path(s) => Raw::Path(s),
            Token::Word(w) => Raw::Word(w),
            Token::Punct('[') => Raw::List(self.items(']', depth)?),
            Token::Punct('(') => Raw::Tuple(self.items(')', depth)?),
            Token::Punct('{') => {
                let mut entries = Vec::new();
                while !self.eat('}') {
                    let first = self.word()?;
                    let type_name = self.type_name(first)?;
                    let key = match self.next()? {
                        Token::Word(w) | Token::Str(w) => w,
                        other => return Err(self.located(&format!("expected a dictionary key, found {other:?}"))),
                    };
                    self.expect('=')?;
                    let value = self.raw(depth + 1)?;
                    entries.push((type_name, key, value));
                }
                Raw::Dict(entries)
            }
            other => return Err(self.located(&format!("expected a value, found {other:?}"))),
        })
    }

    fn items(&mut self, close: char, depth: usize) -> Result<Vec<Raw>> {
        let mut items = Vec::new();
        while !self.eat(close) {
            items.push(self.raw(depth + 1)?);
            if !self.eat(',') {
                self.expect(close)?;
                break;
            }
        }
        Ok(items)
    }

    /// `( key = value ... )` metadata of a prim or attribute, with the value types each key has.
    fn metadata(&mut self, fields: &mut Vec<(String, FieldValue)>) -> Result<()> {
        if !self.eat('(') {
            return Ok(());
        }
        while !self.eat(')') {
            let key = self.word()?;
            self.expect('=')?;
            let raw = self.raw(0)?;
            let value = match (&key[..], raw) {
                ("clips" | "customData" | "assetInfo", raw) => typed("dictionary", raw),
                ("interpolation" | "kind", raw) => typed("token", raw),
                ("doc" | "documentation", raw) => typed("string", raw),
                (_, Raw::Number(x)) => Ok(FieldValue::Double(x)),
                (_, Raw::Str(s)) => Ok(FieldValue::String(s)),
                (_, Raw::Dict(d)) => typed("dictionary", Raw::Dict(d)),
                (_, _) => Ok(FieldValue::Unsupported(format!("metadata {key}"))),
            }
            .map_err(|e| self.located(&e))?;
            let key = if key == "doc" { "documentation".to_owned() } else { key };
            fields.push((key, value));
        }
        Ok(())
    }

    /// One prim under `parent`; returns its name.
    fn prim(&mut self, parent: &str, depth: usize) -> Result<String> {
        if depth > MAX_NESTING {
            return Err(self.located("prims nest too deep"));
        }
        let specifier = match self.word()?.as_str() {
            "def" => 0,
            "over" => 1,
            "class" => 2,
            other => return Err(self.located(&format!("expected def, over or class, found {other:?}"))),
        };
        let mut fields = vec![("specifier".to_owned(), FieldValue::Specifier(specifier))];
        if let Some(Token::Word(_)) = self.peek() {
            let type_name = self.word()?;
            fields.push(("typeName".to_owned(), FieldValue::Token(type_name)));
        }
        let name = self.string()?;
        if name.is_empty() || name.contains(['/', '.', '[', ']']) {
            return Err(self.located(&format!("{name:?} is not a prim name")));
        }
        let path = if parent == "/" { format!("/{name}") } else { format!("{parent}/{name}") };
        self.metadata(&mut fields)?;
        self.expect('{')?;
        let (mut properties, mut children) = (Vec::<String>::new(), Vec::new());
        while !self.eat('}') {
            match self.peek() {
                Some(Token::Word(w)) if matches!(w.as_str(), "def" | "over" | "class") => children.push(self.prim(&path, depth + 1)?),
                _ => {
                    let property = self.property(&path)?;
                    if !properties.contains(&property) {
                        properties.push(property);
                    }
                }
            }
        }
        if !properties.is_empty() {
            fields.push(("properties".to_owned(), FieldValue::TokenVector(properties)));
        }
        if !children.is_empty() {
            fields.push(("primChildren".to_owned(), FieldValue::TokenVector(children)));
        }
        if self.layer.specs.insert(path.clone(), Spec { spec_type: SpecType::Prim, fields }).is_some() {
            return Err(self.located(&format!("prim {path} is defined twice")));
        }
        Ok(name)
    }

    /// One attribute or relationship line; returns the property name.
    fn property(&mut self, prim: &str) -> Result<String> {
        let mut first = self.word()?;
        let mut uniform = false;
        while first == "uniform" || first == "custom" || first == "varying" {
            uniform |= first == "uniform";
            first = self.word()?;
        }
        if first == "rel" {
            let name = self.word()?;
            let mut targets = Vec::new();
            if self.eat('=') {
                match self.raw(0)? {
                    Raw::Path(p) => targets.push(p),
                    Raw::List(items) => {
                        for item in items {
                            match item {
                                Raw::Path(p) => targets.push(p),
                                other => return Err(self.located(&format!("expected a target path, found {other:?}"))),
                            }
                        }
                    }
                    other => return Err(self.located(&format!("expected target paths, found {other:?}"))),
                }
            }
            let fields = vec![
                ("custom".to_owned(), FieldValue::Bool(false)),
                ("variability".to_owned(), FieldValue::Variability(1)),
                ("targetPaths".to_owned(), FieldValue::Paths(targets)),
            ];
            self.layer.specs.insert(format!("{prim}.{name}"), Spec { spec_type: SpecType::Relationship, fields });
            return Ok(name);
        }
        let type_name = self.type_name(first)?;
        let word = self.word()?;
        let (name, samples) = match word.strip_suffix(".timeSamples") {
            Some(name) => (name.to_owned(), true),
            None => (word, false),
        };
        let path = format!("{prim}.{name}");
        let spec = self.layer.specs.entry(path.clone()).or_insert_with(|| Spec {
            spec_type: SpecType::Attribute,
            fields: vec![
                ("typeName".to_owned(), FieldValue::Token(type_name.clone())),
                ("custom".to_owned(), FieldValue::Bool(false)),
                ("variability".to_owned(), FieldValue::Variability(u32::from(uniform))),
            ],
        });
        if spec.spec_type != SpecType::Attribute {
            return Err(self.located(&format!("{path} is declared twice as different kinds")));
        }
        let mut fields = std::mem::take(&mut spec.fields);
        let result = (|| {
            if samples {
                self.expect('=')?;
                self.expect('{')?;
                let mut list = Vec::new();
                while !self.eat('}') {
                    let time = match self.next()? {
                        Token::Number(t) => t,
                        other => return Err(self.located(&format!("expected a sample time, found {other:?}"))),
                    };
                    self.expect(':')?;
                    let raw = self.raw(0)?;
                    list.push((time, typed(&type_name, raw).map_err(|e| self.located(&e))?));
                    if !self.eat(',') {
                        self.expect('}')?;
                        break;
                    }
                }
                fields.retain(|(n, _)| n != "timeSamples");
                fields.push(("timeSamples".to_owned(), FieldValue::TimeSamples(list)));
            } else {
                if self.eat('=') {
                    let raw = self.raw(0)?;
                    let value = typed(&type_name, raw).map_err(|e| self.located(&e))?;
                    fields.push(("default".to_owned(), value));
                }
                self.metadata(&mut fields)?;
            }
            Ok(())
        })();
        if let Some(spec) = self.layer.specs.get_mut(&path) {
            spec.fields = fields;
        }
        result.map(|()| name)
    }
}
