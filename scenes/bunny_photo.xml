<?xml version="1.0" encoding="utf-8"?>
<!-- bunny.xml as a photograph would show it: dark patches on the bunny, a textured
     floor, ambient light and sensor noise (bunny_photo.toml). Its exact masks are
     written too; the real-capture test ignores them and imports the photos instead
     (docs/real_captures.md). Same bunny and light as bunny.xml; the cameras start higher
     (22 degrees, so that every view sees only floor behind the bunny). -->
<scene version="3.0.0">
    <!-- Vertex colours (shadowcarve.scene.meshes.bunny_painted) as the albedo. -->
    <shape type="ply" id="bunny">
        <string name="filename" value="meshes/bunny_painted.ply"/>
        <bsdf type="diffuse">
            <texture type="mesh_attribute" name="reflectance">
                <string name="name" value="vertex_color"/>
            </texture>
        </bsdf>
    </shape>

    <!-- A 100 x 100 floor at y = 0 with a two-tone checkerboard (cells of 0.5 units);
         large enough that no camera sees past it: thresholding would take the black
         beyond it for shadow. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="50"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <texture type="checkerboard" name="reflectance">
                <rgb name="color0" value="0.35"/>
                <rgb name="color1" value="0.6"/>
                <transform name="to_uv">
                    <scale x="100" y="100"/>
                </transform>
            </texture>
        </bsdf>
    </shape>

    <emitter type="point" id="light">
        <point name="position" x="1.5" y="3.0" z="1.0"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
