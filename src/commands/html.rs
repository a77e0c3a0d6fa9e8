//! HTML pages from templates (minijinja), with one escaper: every value is HTML-escaped unless the template marks
//! it `safe` (the inline SVG figures, which lfd drew itself).

use serde::Serialize;

/// Renders `template` (named `name`, ending in `.html` so that auto-escaping is on) with `data`.
pub fn render(name: &'static str, template: &'static str, data: &impl Serialize) -> String {
    let mut env = minijinja::Environment::new();
    let rendered = env
        .add_template(name, template)
        .and_then(|()| env.get_template(name))
        .and_then(|t| t.render(minijinja::Value::from(minijinja::value::Serde(data))));
    // The templates are part of the binary and tested; a failure is a bug, shown on the page rather than hidden.
    rendered.unwrap_or_else(|e| format!("<!doctype html><p>lfd could not render this page: {e}</p>\n"))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize)]
    struct D {
        text: &'static str,
    }

    #[test]
    fn values_are_escaped_once_by_the_template() {
        let html = super::render("t.html", "<p title=\"{{ text }}\">{{ text }}</p>", &D { text: "a<b & \"c\"" });
        assert_eq!(html, "<p title=\"a&lt;b &amp; &quot;c&quot;\">a&lt;b &amp; &quot;c&quot;</p>");
    }
}
