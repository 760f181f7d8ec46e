/* fluxprobe docs: a Worker for pages opened from file://.
 *
 * Browsers refuse `new Worker(url)` on file:// pages, and the theme's search runs in a
 * worker. Under file:// this replaces `Worker` with one that runs the script in a hidden
 * same-origin iframe: messages go through the iframe's window, `importScripts` loads
 * scripts in order and returns a Promise (the search worker awaits it). Served over HTTP
 * nothing changes. Written for this site (the theme's offline plugin would otherwise load
 * a shim from a CDN; the name keeps it from doing so).
 */
(function () {
  "use strict";
  if (location.protocol !== "file:") return;

  function FrameWorker(url) {
    var target = document.createElement("div"); // an EventTarget that old browsers have
    var frame = document.createElement("iframe");
    frame.hidden = true;
    document.body.appendChild(frame);
    var win = frame.contentWindow;
    var self = this;
    this.onmessage = null;
    this.onerror = null;
    this.addEventListener = target.addEventListener.bind(target);
    this.removeEventListener = target.removeEventListener.bind(target);
    this.dispatchEvent = target.dispatchEvent.bind(target);

    // the worker's global functions, defined before its script runs
    win.postMessage = function (data) {
      window.setTimeout(function () {
        var ev = new MessageEvent("message", { data: data });
        self.dispatchEvent(ev);
        if (self.onmessage) self.onmessage(ev);
      }, 0);
    };
    win.importScripts = function () {
      var urls = Array.prototype.slice.call(arguments);
      return urls.reduce(function (done, src) {
        return done.then(function () {
          return new Promise(function (resolve, reject) {
            var s = win.document.createElement("script");
            s.src = src;
            s.onload = function () { resolve(); };
            s.onerror = function () { reject(new Error("cannot load " + src)); };
            win.document.body.appendChild(s);
          });
        });
      }, Promise.resolve());
    };
    win.addEventListener("error", function (e) {
      self.dispatchEvent(new ErrorEvent("error", { message: e.message, error: e.error }));
      if (self.onerror) self.onerror(e);
    });

    this._ready = new Promise(function (resolve, reject) {
      var s = win.document.createElement("script");
      s.src = new URL(url, location.href).href;
      s.onload = function () { resolve(); };
      s.onerror = function () { reject(new Error("cannot load " + url)); };
      (win.document.body || win.document.documentElement).appendChild(s);
    });
    this._frame = frame;
  }

  FrameWorker.prototype.postMessage = function (data) {
    var win = this._frame.contentWindow;
    this._ready.then(function () {
      win.dispatchEvent(new MessageEvent("message", { data: data }));
    });
  };

  FrameWorker.prototype.terminate = function () {
    this._frame.remove();
  };

  window.Worker = FrameWorker;
})();
