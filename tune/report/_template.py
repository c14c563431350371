"""The report's Jinja2 template: inline CSS, no external resources."""

TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{{ title }}</title>
<style>
  body { font-family: system-ui, sans-serif; margin: 0 auto; max-width: 1100px; padding: 1em 2em;
         color: #222; line-height: 1.45; }
  h1 { margin-bottom: 0.1em; }
  .subtitle, .generated { color: #666; margin-top: 0; }
  nav ol { columns: 2; }
  section { border-top: 1px solid #ddd; margin-top: 1.5em; }
  figure { margin: 1em 0; }
  figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
  figcaption { color: #555; font-size: 0.9em; }
  table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
  caption { text-align: left; color: #555; padding-bottom: 0.3em; }
  th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
  th { background: #f4f4f4; }
  td:first-child, th:first-child { text-align: left; }
  .warnings { background: #fff4e5; border-left: 4px solid #f0a030; padding: 0.5em 1em; }
  .warnings li { margin: 0.3em 0; }
</style>
</head>
<body>
<h1>{{ title }}</h1>
{% if subtitle %}<p class="subtitle">{{ subtitle }}</p>{% endif %}
<p class="generated">generated {{ generated }} by diffsim report</p>
<nav><ol>
{% for section in sections %}
  <li><a href="#{{ section.anchor }}">{{ section.title }}</a></li>
{% endfor %}
</ol></nav>
{% for section in sections %}
<section id="{{ section.anchor }}">
<h2>{{ section.title }}</h2>
{% for block in section.blocks %}
{% if block.kind == "paragraph" %}
<p>{{ block.text }}</p>
{% elif block.kind == "image" %}
<figure><img src="{{ block.data_uri }}" alt="{{ block.alt or block.caption }}">
{% if block.caption %}<figcaption>{{ block.caption }}</figcaption>{% endif %}</figure>
{% elif block.kind == "table" %}
<table>
{% if block.caption %}<caption>{{ block.caption }}</caption>{% endif %}
<thead><tr>{% for h in block.header %}<th>{{ h }}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in block.rows %}
<tr>{% for cell in row %}<td>{{ cell }}</td>{% endfor %}</tr>
{% endfor %}
</tbody>
</table>
{% elif block.kind == "warnings" %}
<div class="warnings"><ul>
{% for item in block.items %}<li>{{ item }}</li>{% endfor %}
</ul></div>
{% endif %}
{% endfor %}
</section>
{% endfor %}
<div id="render-check" data-images="{{ images }}" data-rendered="pending" hidden></div>
<script>
  // Count the figures the browser decoded: what the headless-browser test reads back from
  // the attribute (the element is hidden: it is no text for a reader).
  window.addEventListener("load", function () {
    var images = Array.prototype.slice.call(document.images);
    var rendered = images.filter(function (im) { return im.complete && im.naturalWidth > 0; });
    var check = document.getElementById("render-check");
    check.setAttribute("data-rendered", String(rendered.length));
  });
</script>
</body>
</html>
"""
