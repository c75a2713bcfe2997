/* pandas-nb course website: draw the saved 3D views of a page without a kernel.
 *
 * The page carries the widget state of its live views (a <script type="application/vnd.jupyter.
 * widget-state+json">, written by myst-nb from the notebook's metadata) and one <script type=
 * "application/vnd.jupyter.widget-view+json"> where each view goes. This file renders them with
 * the HTML widget manager (@jupyter-widgets/html-manager, vendored beside it with require.js and
 * pythreejs' front end), loading every module from the site's own _static folder: nothing comes
 * from a CDN, so the page works from the disk and offline.
 *
 * An interpolation player also carries its frames (<script type="application/json" class=
 * "pandas-nb-player-frames">, from pandas_nb.viz.embed.player_frames). Its t slider writes the
 * frame at t (a linear blend of the two embedded frames around it) into the middle view's position
 * buffer, through the buffer's widget model, as the kernel would; Play moves the slider.
 *
 * When every view is drawn, <body> gets data-pandas-nb-widgets="ready" (or "error", with the
 * message shown in place of the view and logged to the console).
 */
(function () {
  "use strict";
  var script = document.currentScript.src;
  var root = script.slice(0, script.lastIndexOf("/") + 1);         // .../_static/
  var vendor = root + "vendor/";
  var files = vendor + "html-manager/";
  // The widget manager's bundles find their files (Font Awesome) beside their module's URL, which
  // require.js derives from these paths (the modules themselves are defined by libembed-amd.js).
  window.__jupyter_widgets_assets_path__ = files;
  window.requirejs.config({
    paths: {
      "@jupyter-widgets/base": files + "base",
      "@jupyter-widgets/base7": files + "base7",
      "@jupyter-widgets/controls": files + "controls",
      "@jupyter-widgets/controls7": files + "controls7",
      "@jupyter-widgets/html-manager": files + "html-manager",
      "jupyter-threejs": vendor + "jupyter-threejs/index",
      three: vendor + "jupyter-threejs/three",
    },
  });

  // ipywidgets typesets LaTeX in descriptions with MathJax 2's API unless the manager has a
  // typesetter; the site loads MathJax 3
  var typesetter = {
    typeset: function (el) {
      if (window.MathJax && window.MathJax.typesetPromise) window.MathJax.typesetPromise([el]);
    },
  };

  function load(name) {
    return new Promise(function (resolve, reject) {
      window.requirejs([name], resolve, reject);
    });
  }

  // the manager's module loader: the vendored modules only (no CDN fallback)
  function loader(name) {
    return load(name);
  }

  function bytes(b64) {
    var s = atob(b64);
    var out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out.buffer;
  }

  function player(manager, spec) {
    var k = spec.shape[0], n = spec.shape[1];
    var frames = new Float32Array(bytes(spec.frames));
    var faces = spec.faces ? new Int32Array(bytes(spec.faces)) : null;
    var ts = spec.t;
    return Promise.all([manager.get_model(spec.slider), manager.get_model(spec.play),
                        manager.get_model(spec.attribute)]).then(function (models) {
      var slider = models[0], play = models[1], attribute = models[2];
      var vertices = new Float32Array(3 * n);
      function show(t) {
        var i = 0;
        while (i < k - 2 && ts[i + 1] < t) i++;
        var w = Math.min(1, Math.max(0, (t - ts[i]) / (ts[i + 1] - ts[i])));
        var a = 3 * n * i, b = a + 3 * n;
        for (var c = 0; c < 3 * n; c++) vertices[c] = (1 - w) * frames[a + c] + w * frames[b + c];
        var data;
        if (faces) {                                     // per-face colours: three corners per face
          data = new Float32Array(3 * faces.length);
          for (var f = 0; f < faces.length; f++) {
            var v = 3 * faces[f];
            data[3 * f] = vertices[v]; data[3 * f + 1] = vertices[v + 1]; data[3 * f + 2] = vertices[v + 2];
          }
        } else {
          data = vertices.slice();                       // the model keeps the array it is given
        }
        // a new ndarray of the same kind as the buffer's, so that the model sees a change
        var current = attribute.get("array");
        var next = Object.assign(Object.create(Object.getPrototypeOf(current)), current);
        next.data = data;
        attribute.set("array", next);
      }
      slider.on("change:value", function () {
        var t = slider.get("value");
        show(t);
        var step = Math.round(t * play.get("max"));
        if (play.get("value") !== step) play.set("value", step);
      });
      play.on("change:value", function () {
        var t = play.get("value") / play.get("max");
        if (Math.abs(slider.get("value") - t) > 1e-9) slider.set("value", t);
      });
      show(slider.get("value"));
    });
  }

  function fail(where, err) {
    console.error("pandas-nb widgets:", err);
    var box = document.createElement("pre");
    box.className = "pandas-nb-widget-error";
    box.textContent = "This 3D view could not be drawn: " + err;
    where.parentElement.insertBefore(box, where);
    document.body.dataset.pandasNbWidgets = "error";
  }

  function render(htmlManager) {
    var states = document.querySelectorAll('script[type="application/vnd.jupyter.widget-state+json"]');
    var views = Array.prototype.slice.call(
      document.querySelectorAll('script[type="application/vnd.jupyter.widget-view+json"]'));
    var players = Array.prototype.slice.call(document.querySelectorAll("script.pandas-nb-player-frames"));
    return Promise.all(Array.prototype.map.call(states, function (tag) {
      var manager = new htmlManager.HTMLManager({ loader: loader });
      manager._rendermime = { latexTypesetter: typesetter };
      return manager.set_state(JSON.parse(tag.textContent)).then(function (models) {
        var ids = {};
        models.forEach(function (m) { ids[m.model_id] = m; });
        var drawn = views.map(function (tag) {
          var model = ids[JSON.parse(tag.textContent).model_id];
          if (!model) return Promise.resolve();
          var box = document.createElement("div");
          box.className = "widget-subarea pandas-nb-live";
          tag.parentElement.insertBefore(box, tag);
          return manager.create_view(model).then(function (view) {
            return manager.display_view(view, box);
          }).catch(function (err) { fail(tag, err); });
        });
        return Promise.all(drawn).then(function () {
          return Promise.all(players.map(function (tag) {
            return player(manager, JSON.parse(tag.textContent)).catch(function (err) { fail(tag, err); });
          }));
        });
      });
    }));
  }

  function start() {
    load("@jupyter-widgets/html-manager").then(render).then(function () {
      if (document.body.dataset.pandasNbWidgets !== "error") document.body.dataset.pandasNbWidgets = "ready";
    }).catch(function (err) { fail(document.body.firstElementChild, err); });
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
