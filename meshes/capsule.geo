// Capsule: a rectangle with semicircular end caps (the crawling cell, paper Sec. 4.2),
// total length Lc along x, width Wc, centred at (xc, yc); target edge length h.
DefineConstant[ Lc = {300, Name "Parameters/Lc"}, Wc = {100, Name "Parameters/Wc"},
                xc = {0, Name "Parameters/xc"}, yc = {0, Name "Parameters/yc"},
                h = {9.37, Name "Parameters/h"} ];
SetFactory("OpenCASCADE");
r = Wc / 2;
Rectangle(1) = {xc - Lc / 2 + r, yc - r, 0, Lc - 2 * r, Wc};
Disk(2) = {xc - Lc / 2 + r, yc, 0, r};
Disk(3) = {xc + Lc / 2 - r, yc, 0, r};
BooleanUnion{ Surface{1}; Delete; }{ Surface{2, 3}; Delete; }
Physical Surface("network", 1) = Surface{:};
Mesh.CharacteristicLengthMin = h;
Mesh.CharacteristicLengthMax = h;
Mesh.Algorithm = 6;
