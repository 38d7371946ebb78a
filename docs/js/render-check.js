// For the docs' browser test (tests/docs/test_site.py): once the page has loaded, record in a
// hidden <pre id="render-check"> whether every image rendered (it changes nothing visible).
window.addEventListener("load", function () {
  var images = Array.prototype.slice.call(document.images).map(function (i) {
    return { src: i.getAttribute("src"), ok: i.complete && i.naturalWidth > 0,
             w: i.naturalWidth, h: i.naturalHeight };
  });
  var pre = document.createElement("pre");
  pre.id = "render-check";
  pre.hidden = true;
  pre.setAttribute("data-all-ok", String(images.every(function (r) { return r.ok; })));
  pre.textContent = JSON.stringify(images);
  document.body.appendChild(pre);
});
