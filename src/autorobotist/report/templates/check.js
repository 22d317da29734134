(function(){
  var errors = [];
  window.addEventListener('error', function(e){
    var t = e.target;
    errors.push(t && t !== window && t.src ? 'failed to load ' + t.src : String(e.message || e.type));
  }, true);
  document.addEventListener('securitypolicyviolation', function(e){
    errors.push('blocked by the page policy: ' + e.violatedDirective + ' ' + (e.blockedURI || ''));
  });
  window.addEventListener('load', function(){
    var imgs = Array.prototype.slice.call(document.images);
    var broken = imgs.filter(function(i){ return !(i.complete && i.naturalWidth > 0); });
    var d = document.body.dataset;
    d.images = String(imgs.length);
    d.imagesBroken = String(broken.length);
    d.imagesLoaded = broken.length === 0 ? 'true' : 'false';
    d.errors = String(errors.length);
    if (errors.length) { d.errorList = errors.slice(0, 5).join(' | '); }
  });
})();
